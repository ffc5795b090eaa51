"""The envelope property campaign: random steps per region kind, each checked by the oracle.

For each region kind (half-space, sphere, box, cylinder, cone, polytope, mesh), keep-in and
keep-out scenarios alternate: a random shipped robot (PLRCM, its distal variant, the Panda
laparoscope holding a virtual RCM), a random start a few mm from the boundary, a random part
(a point, a segment or a capsule on the tool), and commands that push into the boundary
(tests/envelope_scenarios.py). Every step is checked by tests/envelope_oracle.py, which knows
the regions' definitions and nothing of ccmc's region code:

- a *violation* is an executed step whose real geometry (FK at q + dq) is more than 1e-6 mm
  past the margin (or, started past it, went deeper);
- an *unnamed* refusal is a step that did not move and whose status does not name the envelope;
- *refused curved keep-in*: steps held because a curved keep-in wall's rows were not enough.

    python benchmarks/envelope_property.py                    # 10^4 steps per kind
    python benchmarks/envelope_property.py --steps 2000 --kinds sphere,mesh --seed 3

Prints one line per kind and exits 1 on any violation or unnamed refusal.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import envelope_scenarios as scenarios


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000, help="steps per region kind")
    parser.add_argument("--kinds", default=",".join(scenarios.KINDS), help="comma-separated region kinds")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    kinds = [k for k in args.kinds.split(",") if k]
    unknown = [k for k in kinds if k not in scenarios.KINDS]
    if unknown:
        parser.error(f"unknown kind(s) {unknown}; kinds: {', '.join(scenarios.KINDS)}")
    warnings.filterwarnings("ignore", message="Solution may be inaccurate")  # the oracle's, checked
    failed = False
    print(f"{'kind':<11} {'steps':>6} {'moved':>6} {'violations':>10} {'unnamed':>8} "
          f"{'curved-in refused':>17} {'worst margin (mm)':>18}  statuses  time")  # fmt: skip
    for kind in kinds:
        start = time.perf_counter()
        tally = scenarios.campaign(kind, args.steps, args.seed)
        d = scenarios.describe(tally)
        statuses = ", ".join(f"{k} {v}" for k, v in sorted(d["statuses"].items()))
        print(f"{kind:<11} {d['steps']:>6} {d['moved']:>6} {d['violations']:>10} {d['unnamed']:>8} "
              f"{d['refused_curved_keep_in']:>17} {d['worst_margin_mm']:>18.3g}  {statuses}  "
              f"{time.perf_counter() - start:.0f} s", flush=True)  # fmt: skip
        for line in tally.violations[:5] + tally.unnamed[:5]:
            print("   ", line)
        failed |= bool(tally.violations or tally.unnamed)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
