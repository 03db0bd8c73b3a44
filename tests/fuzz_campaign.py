"""A long fuzzing run (``make fuzz``): the core's proptest targets and the API's hypothesis state
machine, round after round with fresh random seeds and larger budgets than CI's, until the time
is up or something breaks.

Each round runs

* ``cargo test --release -p roamfree-core --test fuzz_problem --test fuzz_parameters --test
  fuzz_atomicity`` with ``PROPTEST_CASES`` cases per property (a new random seed each run), and
* ``pytest tests/test_fuzz_api.py`` with ``ROAMFREE_FUZZ_EXAMPLES`` sequences of up to
  ``ROAMFREE_FUZZ_STEPS`` calls, ``--hypothesis-seed`` random,

each under a deadline (a hang is a failure, not a stall). A failure stops the run with the
failing output (proptest and hypothesis print the shrunk case and its seed). The summary — cases,
calls, duration, findings — is printed and, with ``--record FILE``, appended to FILE as a
Markdown line (docs/reliability.md keeps the last one).

    python tests/fuzz_campaign.py --minutes 60 [--record docs/fuzz-runs.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import random
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUST_TARGETS = ["fuzz_problem", "fuzz_parameters", "fuzz_atomicity"]
#: the proptest properties in those targets (cases run per round = this × PROPTEST_CASES)
RUST_PROPERTIES = 5


def run(command, env, deadline):
    started = time.monotonic()
    try:
        done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=deadline)
    except subprocess.TimeoutExpired as e:
        output = (e.stdout or b"").decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
        return False, f"HANG: no answer within {deadline} s\n{output[-5000:]}", time.monotonic() - started
    output = done.stdout + done.stderr
    return done.returncode == 0, output, time.monotonic() - started


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--proptest-cases", type=int, default=2000, help="cases per property per round")
    parser.add_argument("--examples", type=int, default=400, help="hypothesis sequences per round")
    parser.add_argument("--steps", type=int, default=60, help="calls per hypothesis sequence at most")
    parser.add_argument("--record", type=Path, help="append the summary to this Markdown file")
    parser.add_argument(
        "--deadline", type=float, default=900.0, help="seconds a round's part may take before it counts as a hang"
    )
    args = parser.parse_args()

    python = sys.executable
    end = time.monotonic() + args.minutes * 60
    began = time.monotonic()
    totals = {"rounds": 0, "rust_cases": 0, "api_sequences": 0, "api_steps": 0}
    failure = None
    # build once, so that the first round's deadline is not spent compiling
    ok, output, _ = run(
        [
            "cargo",
            "test",
            "--release",
            "-p",
            "roamfree-core",
            "--no-run",
            *sum((["--test", t] for t in RUST_TARGETS), []),
        ],
        dict(os.environ),
        3600,
    )
    if not ok:
        sys.exit(f"cargo could not build the fuzz targets:\n{output[-5000:]}")
    while time.monotonic() < end and failure is None:
        seed = random.randrange(2**32)
        env = dict(os.environ, PROPTEST_CASES=str(args.proptest_cases))
        command = ["cargo", "test", "--release", "-q", "-p", "roamfree-core"]
        for target in RUST_TARGETS:
            command += ["--test", target]
        ok, output, seconds = run(command, env, deadline=args.deadline)
        if not ok:
            failure = ("proptest", output)
            break
        totals["rust_cases"] += RUST_PROPERTIES * args.proptest_cases
        with tempfile.NamedTemporaryFile("r", suffix=".log") as log:
            env = dict(
                os.environ,
                ROAMFREE_FUZZ_EXAMPLES=str(args.examples),
                ROAMFREE_FUZZ_STEPS=str(args.steps),
                ROAMFREE_FUZZ_LOG=log.name,
            )
            command = [python, "-m", "pytest", "tests/test_fuzz_api.py", "-q", "-x", f"--hypothesis-seed={seed}"]
            ok, output, seconds = run(command, env, deadline=args.deadline)
            counts = re.findall(r"sequences=(\d+) steps=(\d+)", Path(log.name).read_text())
        for sequences, steps in counts:
            totals["api_sequences"] += int(sequences)
            totals["api_steps"] += int(steps)
        if not ok:
            failure = (f"hypothesis (seed {seed})", output)
            break
        totals["rounds"] += 1
        elapsed = (time.monotonic() - began) / 60
        print(
            f"round {totals['rounds']}: {elapsed:.1f} min, {totals['rust_cases']} proptest cases, "
            f"{totals['api_sequences']} API sequences ({totals['api_steps']} calls)",
            flush=True,
        )
    minutes = (time.monotonic() - began) / 60
    findings = "none" if failure is None else f"FAILED in {failure[0]}"
    summary = (
        f"| {time.strftime('%Y-%m-%d')} | {minutes:.0f} min | {totals['rounds']} | {totals['rust_cases']} | "
        f"{totals['api_sequences']} ({totals['api_steps']} calls) | {findings} | "
        f"{platform.node()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f} at the end |"
    )
    print("\n| date | duration | rounds | proptest cases | API sequences | findings | machine |")
    print("|---|---|---|---|---|---|---|")
    print(summary)
    if args.record:
        with open(args.record, "a") as f:
            f.write(summary + "\n")
    if failure is not None:
        print(f"\n--- {failure[0]} output ---\n{failure[1][-20000:]}")
        sys.exit(1)


if __name__ == "__main__":
    main()
