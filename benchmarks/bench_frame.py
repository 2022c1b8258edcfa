"""When does each head-frame variant help? Monte Carlo on an ICT cohort (no cylindrical rendering).

Each subject: ICT identity weights ~ N(0, 1), optionally scaled as a whole by a head-size factor;
a smile (AU6 + AU12, ICT weight ~ N(0.55, 0.1) per subject). Each scan: the 42 landmark vertices
(``ict_vertex`` of landmarks42.csv) at a random rigid pose (yaw +-20, pitch and roll +-10 degrees,
+-20 mm) with marker noise N(0, sigma) per coordinate. A study of S subjects x T trials goes through
``build_template`` with each frame variant.

Ground truth is the displacement of each landmark in the model's own (head-fixed) coordinates.
Errors, in mm at the 22 muscle markers (type MARK):
* subject: |M_s d_s - D_s|, a subject's mean change d_s mapped to mm through its noise-free neutral
  frame M_s, against its true displacement D_s (the paper's thin lines);
* standard: |mean_s M_s delta - mean_s D_s| (the thick line, mapped through each subject's frame);
* transfer: mean_s |M_s (delta - d*_s)| with d*_s the subject's noise-free change measured with the
  same variant: how far the standard is from what that subject's own clean measurement gives
  (between-subject spread + noise + head-size effects; the method's bias cancels).
Each number is the mean over repetitions of the maximum over markers (and subjects).

Run: python benchmarks/bench_frame.py [--reps 40] [--out benchmarks/RESULTS_frame.md]
"""

from __future__ import annotations

import argparse
import datetime
import sys
import time

import numpy as np
from _common import emit, machine_line
from faceexpr.datasets import ict_facekit
from faceexpr.frame import HeadFrame
from faceexpr.landmarks import SCHEME
from faceexpr.study import Study
from faceexpr.template import build_template

VARIANTS = ("paper", "normalised", "kabsch", "kabsch-normalised")
MARK = np.array([t == "MARK" for t in SCHEME.types])
REF = SCHEME.indices(SCHEME.reference("R"))


def rot(yaw: float, pitch: float, roll: float) -> np.ndarray:
    cy, sy, cp, sp, cr, sr = (
        np.cos(yaw),
        np.sin(yaw),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(roll),
        np.sin(roll),
    )
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    Rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    return Ry @ Rx @ Rz


class Cohort:
    def __init__(self, model) -> None:
        v = SCHEME.ict_vertex
        self.neutral = model.neutral[v].astype(np.float64)
        self.ids = model.identity_deltas[:, v].astype(np.float64)
        names = model.expression_names
        w = model.au_weights({"AU6": 1.0, "AU12": 1.0})
        self.smile = sum(
            k * model.expression_deltas[names.index(n), v].astype(np.float64) for n, k in w.items()
        )

    def draw(
        self, rng, n_subjects: int, size_sd: float, identity: bool = True
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """(neutral (42,3), smile (42,3)) in model coordinates per subject.

        ``identity=False``: every subject is the mean ICT head at smile weight 0.55, differing only in size.
        """
        out = []
        for _ in range(n_subjects):
            w = rng.standard_normal(len(self.ids)) if identity else np.zeros(len(self.ids))
            n = self.neutral + np.tensordot(w, self.ids, axes=1)
            e = n + (rng.normal(0.55, 0.1) if identity else 0.55) * self.smile
            c = n.mean(axis=0)
            s = 1.0 + size_sd * float(np.clip(rng.standard_normal(), -2, 2))
            out.append((c + s * (n - c), c + s * (e - c)))
        return out


def one_study(rng, subjects, n_trials: int, sigma: float, misplace: float) -> Study:
    st = Study(source="benchmarks/bench_frame.py")
    for s, (n, e) in enumerate(subjects):
        for t in range(n_trials):
            for name, pts in (("neutral", n), ("smile", e)):
                R = rot(*np.radians(rng.uniform([-20, -10, -10], [20, 10, 10])))
                p = (pts - pts.mean(0)) @ R.T + rng.uniform(-20, 20, 3) + pts.mean(0)
                p = p + rng.normal(0, sigma, p.shape)
                if (
                    misplace and t == 0 and name == "neutral"
                ):  # one marker placed badly once per subject
                    p[REF[0]] += misplace * np.array([0.0, 1.0, 0.0])
                st.add(s, t, name, p)
    return st


def errors(subjects, tpl, clean, frame: str) -> tuple[float, float, float]:
    Ms, D = [], []
    dstar = clean.subject_deltas
    for n, e in subjects:
        f = HeadFrame.from_points(
            n[REF[0]], n[REF[1]], n[REF[2]], scale_normalised=frame.endswith("normalised")
        )
        Ms.append(f)
        D.append(e - n)
    subj = max(
        np.linalg.norm(f.to_displacement(d) - Dd, axis=1)[MARK].max()
        for f, d, Dd in zip(Ms, tpl.subject_deltas, D)
    )
    std_mm = np.mean([f.to_displacement(tpl.delta) for f in Ms], axis=0)
    std = np.linalg.norm(std_mm - np.mean(D, axis=0), axis=1)[MARK].max()
    tr = np.mean(
        [np.linalg.norm(f.to_displacement(tpl.delta - ds), axis=1) for f, ds in zip(Ms, dstar)],
        axis=0,
    )
    return float(subj), float(std), float(tr[MARK].max())


def scenario(
    cohort,
    reps: int,
    n_subjects: int,
    n_trials: int,
    sigma: float,
    size_sd: float,
    misplace: float,
    seed: int,
    identity: bool = True,
):
    res = {v: [] for v in VARIANTS}
    rng = np.random.default_rng(seed)
    for _ in range(reps):
        subjects = cohort.draw(rng, n_subjects, size_sd, identity)
        st = one_study(rng, subjects, n_trials, sigma, misplace)
        clean = one_study(np.random.default_rng(0), subjects, 2, 0.0, 0.0)
        for v in VARIANTS:
            res[v].append(
                errors(
                    subjects,
                    build_template(st, "smile", frame=v),
                    build_template(clean, "smile", frame=v),
                    v,
                )
            )
    return {v: np.mean(r, axis=0) for v, r in res.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=40)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    t0 = time.perf_counter()
    cohort = Cohort(ict_facekit())
    scen = [
        ("no noise (bias of the method)", 5, 5, 0.0, 0.0, 0.0),
        ("marker noise 0.25 mm", 5, 5, 0.25, 0.0, 0.0),
        ("marker noise 0.5 mm", 5, 5, 0.5, 0.0, 0.0),
        ("marker noise 1.0 mm", 5, 5, 1.0, 0.0, 0.0),
        ("0.5 mm + earlobe 3 mm off once per subject", 5, 5, 0.5, 0.0, 3.0),
        ("head size SD 7 %, no noise", 5, 5, 0.0, 0.07, 0.0),
        ("head size SD 7 % + 0.5 mm", 5, 5, 0.5, 0.07, 0.0),
        ("marker noise 0.5 mm, 10 subjects x 10 trials", 10, 10, 0.5, 0.0, 0.0),
        ("size only: mean head, weight 0.55, size SD 7 %, no noise", 5, 5, 0.0, 0.07, 0.0),
        ("size only: mean head, weight 0.55, size SD 15 %, no noise", 5, 5, 0.0, 0.15, 0.0),
    ]
    lines = [
        "| scenario (S x T) | "
        + " | ".join(f"{v}: subject / standard / transfer" for v in VARIANTS)
        + " |",
        "|---|" + "---|" * len(VARIANTS),
    ]
    for k, (name, S, T, sigma, size_sd, mis) in enumerate(scen):
        r = scenario(
            cohort,
            args.reps,
            S,
            T,
            sigma,
            size_sd,
            mis,
            seed=100 + k,
            identity=not name.startswith("size only"),
        )
        cells = [" / ".join(f"{x:.2f}" for x in r[v]) for v in VARIANTS]
        lines.append(f"| {name} ({S} x {T}) | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    took = time.perf_counter() - t0
    head = [
        "# Head-frame variants on an ICT cohort",
        "",
        f"Command: `python benchmarks/bench_frame.py --reps {args.reps}` ({took:.0f} s)",
        f"Machine: {machine_line()}, Python {sys.version.split()[0]}, "
        f"NumPy {np.__version__}; date {datetime.date.today().isoformat()}",
        "",
        "Errors in mm at the 22 muscle markers, mean over repetitions of the max over markers (and subjects);",
        "see the script's docstring for the definitions. `subject` = a subject's mean change (thin line),",
        "`standard` = the cohort value (thick line), `transfer` = distance of the standard from each",
        "subject's own noise-free change (same frame variant; the method's bias cancels).",
        "",
    ]
    text = "\n".join(head + lines) + "\n"
    emit(text, args.out)


if __name__ == "__main__":
    main()
