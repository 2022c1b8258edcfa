"""Fit the offset rule of faceexpr.detect on the TUNING identities only (ICT seeds 3000-3009).

For each tuning head (frontal pose, untextured scan from ``scan_from_mesh``) the detector runs with
its rule switched off; the offset of each true point (the ICT vertex of the scheme) from the
detected one is taken in the frontal camera's frame (right, up, back, mm). The rule is the mean
offset over the identities, mirror pairs averaged (the right point's offset mirrored onto the
left's and back), for every point. The detector shifts each point by the (right, up) part in the
face's plane and casts it back onto the surface along the frontal view's ray, so the surface, not
the rule, decides the depth; the earlobes take the full 3-D offset and go back radially onto the
range image. The held-out heads of the benchmark (seeds 1000-1004) are never used here.

    python benchmarks/fit_detect_rule.py --write python/faceexpr/data/detect_rule.json

Needs the ICT data and the MediaPipe models (../shared/data or $FACEEXPR_DATA_DIR).
"""

from __future__ import annotations

import argparse
import datetime
import json
import warnings

import faceexpr
import numpy as np
from faceexpr import detect
from faceexpr.landmarks import SCHEME
from landmark_cases import TUNING_SEEDS, posed_scans


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    model = faceexpr.datasets.ict_facekit()
    cases = [posed_scans(model, seed, "frontal")[:2] for seed in TUNING_SEEDS]
    detect.rules._USE_RULE = False
    offs = []
    raw_err = []
    for seed, (scan, truth) in zip(TUNING_SEEDS, cases):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", detect.DetectionWarning)
            lm = detect.detect_landmarks(scan)
        raw_err.append(np.linalg.norm(truth - lm.xyz, axis=1))
        v = lm.meta["view"]
        back = np.asarray(v["back"])
        up = np.asarray(v["up"])
        right = np.cross(up, back)
        e = truth - lm.xyz
        offs.append(np.stack([e @ right, e @ up, e @ back], axis=-1))
        print(seed, f"median |error| {np.nanmedian(np.linalg.norm(e, axis=1)):.2f} mm", flush=True)
    O = np.array(offs)  # (identities, 42, 3)
    mean = np.nanmean(O, axis=0)
    flip = np.array([-1.0, 1.0, 1.0])  # mirror: the right axis changes sign
    sym = 0.5 * (mean + mean[list(SCHEME.mirror)] * flip)
    sd = np.nanstd(O, axis=0)
    # keep the offset only where it helps on the tuning heads themselves: on steep surfaces (the
    # alae, the mouth's shadow) a shift in the face's plane lands the ray on the wrong slope
    candidate = {
        c: [float(x) for x in sym[i]]
        for i, c in enumerate(SCHEME.codes)
        if np.isfinite(sym[i]).all()
    }
    detect.rules._USE_RULE = True
    detect.rules._load_rule.cache_clear()
    orig = detect.rules._load_rule
    detect.rules._load_rule = lambda: {k: tuple(v) for k, v in candidate.items()}  # type: ignore[assignment]
    ruled_err = []
    for scan, truth in cases:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", detect.DetectionWarning)
            lm = detect.detect_landmarks(scan)
        ruled_err.append(np.linalg.norm(truth - lm.xyz, axis=1))
    detect.rules._load_rule = orig
    raw_med = np.nanmedian(np.array(raw_err), axis=0)
    ruled_med = np.nanmedian(np.array(ruled_err), axis=0)
    # a mirror pair keeps or drops the offset together (by their summed medians)
    pair_gain = (raw_med - ruled_med) + (raw_med - ruled_med)[list(SCHEME.mirror)]
    keep = {c for i, c in enumerate(SCHEME.codes) if pair_gain[i] > 0.4}
    for i, c in enumerate(SCHEME.codes):
        print(
            f"{c:7s} tuning median {raw_med[i]:5.2f} -> {ruled_med[i]:5.2f} mm {'kept' if c in keep else 'dropped'}"
        )
    out = {
        "what": "faceexpr.detect offset rule: mean (ICT vertex - detected point) in the frontal camera frame (right, up, back), mm, mirror pairs averaged",
        "fitted_on": f"ICT identities seeds {TUNING_SEEDS[0]}-{TUNING_SEEDS[-1]} (tuning set only; held-out 1000-1004 never used), frontal pose, untextured scan_from_mesh scans",
        "command": "python benchmarks/fit_detect_rule.py --write python/faceexpr/data/detect_rule.json",
        "date": f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC",
        "offsets_mm": {c: [round(x, 2) for x in v] for c, v in candidate.items() if c in keep},
        "tuning_median_mm": {
            c: [round(float(raw_med[i]), 2), round(float(ruled_med[i]), 2)]
            for i, c in enumerate(SCHEME.codes)
        },
        "sd_mm": {
            c: [round(float(x), 2) for x in sd[i]]
            for i, c in enumerate(SCHEME.codes)
            if np.isfinite(sd[i]).all()
        },
    }
    text = json.dumps(out, indent=1)
    print(text)
    if args.write:
        with open(args.write, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
