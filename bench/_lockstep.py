"""Estimators run in lockstep: each one's next cycle (a generator's next step) in turn, round
after round, until every one has returned, so that the varying load of a shared machine falls
on all of them alike (`online_latency.py`, `real_logs.py`)."""

import time


def in_turn(steps, pause=0.0, on_round=None, on_failure=None):
    """Advance each generator of ``steps`` (a dict) once per round until each has returned; their
    return values, by key. ``pause``: seconds asleep after each step; ``on_round(k)``: called
    before round k = 1, 2, …; ``on_failure(key, error)``: a generator that raises is dropped and
    reported there (without it, the error propagates)."""
    steps, done, k = dict(steps), {}, 0
    while steps:
        k += 1
        if on_round is not None:
            on_round(k)
        for key in list(steps):
            try:
                next(steps[key])
            except StopIteration as stop:
                done[key] = stop.value
                del steps[key]
            except Exception as error:
                if on_failure is None:
                    raise
                on_failure(key, error)
                del steps[key]
            if pause > 0:
                time.sleep(pause)
    return done
