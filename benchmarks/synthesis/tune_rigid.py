"""On TUNING identities only (seeds 2000-2004 by default): the 3-D method's result off the scanner's
axis against its result at offset 0, with the targets through both sides' frames
(``sides="both"``) and through the rigid transfer (``sides="rigid"``: the template's change on the
reference head turned by the Kabsch rotation of the six rigid points), the smile, the simulated
operator's landmarks (measured about each scanner's axis, so a grazed earlobe moves with it).

Per head and offset: the well-sampled comparison of ``bench_surface.py`` section C (RMS / max mm
over the face samples both scans sample well), and the face RMS to the truth. The issue's goal is
0.1 mm RMS and 1 mm max at every offset::

    python benchmarks/synthesis/tune_rigid.py [--seeds 2000,2001] [--write FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import faceexpr

sys.path.insert(0, str(Path(__file__).parent))
import bench_surface as B
import common as C
import offaxis_cases

SIDES = ("both", "rigid")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default=",".join(map(str, C.TUNING_SEEDS)))
    ap.add_argument("--write", default=None)
    args = ap.parse_args()
    seeds = C.tuning_seeds(ap, args.seeds)
    model = faceexpr.datasets.ict_facekit()
    lines, worst = B.offset_consistency(model, seeds, SIDES)
    summary = B.consistency_summary(worst, len(seeds) * (len(offaxis_cases.OFFSETS) - 1))
    title = "Both sides' frames against the rigid transfer, off the scanner's axis (tuning heads)"
    header = C.tuning_header(title, "tune_rigid.py", seeds, args.seeds) + [""]
    C.emit("\n".join(header + lines + summary) + "\n", args.write)


if __name__ == "__main__":
    main()
