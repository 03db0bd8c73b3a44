"""The fixed-lag window slides only after an update that converged.

An update stops by a stop rule or at its iteration cap (``estimate(iterations=k)``). After one
that stopped at the cap its poses have not converged, and marginalizing them would freeze an
unconverged estimate in the prior: the next slide waits (``stats.slide_postponed``) and the
window stretches, up to twice its length; then it slides anyway and says so
(``stats.marginalized_unconverged``). Checked on the diff-drive simulation with a GPS, against
the window's own definition: its span, and which update marginalized what.
"""

from __future__ import annotations

import numpy as np
import roamfree as rf

LAG = 2.0
DT = 0.1  # encoder period of DiffDriveScenario at 10 Hz


def run(iterations: int, tolerances: tuple[float, float, float, float] | None):
    scenario = rf.sim.DiffDriveScenario(duration=12.0, encoder_rate=1 / DT, seed=1)
    enc, gps = scenario.encoders(), scenario.gps(rate=1.0, displacement=(0.0, 0.0, 0.0), std=0.05)
    RF = rf.FusionProblem(fixed_lag_length=LAG, t0=0.0)
    if tolerances is not None:
        RF.set_tolerances(*tolerances)
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [scenario.r], fixed=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [scenario.L], fixed=True)
    RF.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    updates, j = [], 0
    for t, z in zip(enc.t, enc.z):
        RF.add_measurement("Odo", t, z, enc.cov)
        while j < len(gps.t) and gps.t[j] <= t + 1e-9:
            RF.add_measurement("GPS", gps.t[j], gps.z[j], gps.cov)
            j += 1
        RF.estimate(iterations=iterations)
        tw = RF.get_window()[0]
        updates.append((RF.stats, tw[-1] - tw[0]))
    return updates


def test_the_window_waits_for_a_converged_update_and_stretches_at_most_twice():
    # one iteration and no stop rule: most updates stop at their cap
    updates = run(1, (0.0, 0.0, 0.0, 0.0))
    capped = [s.termination == "max_iterations" for s, _ in updates]
    assert np.mean(capped) > 0.5
    for (s, _), before in zip(updates[1:], capped[:-1]):
        if before:
            # poses leave after an unconverged update only when the window is at its stretch
            assert s.marginalized_poses == 0 or s.marginalized_unconverged
        else:
            assert not (s.slide_postponed or s.marginalized_unconverged)
    spans = np.array([span for _, span in updates])
    assert spans.max() <= 2 * LAG + DT + 1e-9, f"the window stretched to {spans.max():.2f} s"
    assert spans.max() >= 2 * LAG - DT, f"the window never stretched ({spans.max():.2f} s)"
    assert any(s.slide_postponed for s, _ in updates) and any(s.marginalized_unconverged for s, _ in updates)


def test_converged_updates_slide_the_window_every_time():
    updates = run(50, None)
    assert all(s.termination != "max_iterations" for s, _ in updates)
    assert not any(s.slide_postponed or s.marginalized_unconverged for s, _ in updates)
    spans = np.array([span for _, span in updates])
    assert spans.max() <= LAG + DT + 1e-9, f"the window is {spans.max():.2f} s long, more than its lag"
    assert sum(s.marginalized_poses for s, _ in updates) > 0
