"""The paper's experiment end to end on the ICT Face Model: simulate a study, build a template, plot it.

Needs the ICT Face Model (``../shared/data/ict-facekit`` or ``$FACEEXPR_DATA_DIR``). Simulates
``subjects x trials`` pairs of (neutral, smiling) cylindrical scans with marker noise and random
head pose, measures the smile as a template in the paper's head frame, and writes into ``--out``:
``study.csv`` (the measured points), ``smile_template.json``, ``smile_figure3.png`` (the paper's
figure 3: change of a, b, c per feature point) and ``recovery.json`` (how far the measured template
is from the simulation's truth, mm per feature point).

    python examples/simulated_study.py --out out/study             # 5 subjects x 5 trials
    python examples/simulated_study.py --out out/study --small     # 3 x 2, for CI
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import faceexpr as fx
import numpy as np
from faceexpr.demo import plot_template_png


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/simulated_study"))
    ap.add_argument("--small", action="store_true", help="3 subjects x 2 trials (for CI)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    model = fx.datasets.ict_facekit()
    n_subjects, n_trials = (3, 2) if args.small else (5, 5)
    sim = fx.simulate.simulation(
        model, n_subjects=n_subjects, n_trials=n_trials, expression="smile", seed=args.seed
    )
    sim.study.to_csv(args.out / "study.csv")
    template = fx.build_template(sim.study, "smile", bootstrap=200 if args.small else 2000)
    template.save(args.out / "smile_template.json")
    plotter = plot_template_png(template, args.out / "smile_figure3.png")
    err = sim.recovery_error(template)  # (42,) mm against the noise-free truth
    summary = {
        "design": f"{n_subjects} subjects x {n_trials} trials, seed {args.seed}",
        "recovery_error_mm": {
            "median": round(float(np.median(err)), 3),
            "max": round(float(np.max(err)), 3),
            "per_point": {c: round(float(e), 3) for c, e in zip(fx.SCHEME.codes, err)},
        },
        "plot": plotter,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    (args.out / "recovery.json").write_text(json.dumps(summary, indent=1))
    print(
        f"{summary['design']}: template recovered to median {summary['recovery_error_mm']['median']} mm, "
        f"max {summary['recovery_error_mm']['max']} mm per feature point; {summary['seconds']} s"
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
