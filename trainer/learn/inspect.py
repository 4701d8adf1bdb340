"""Where a PAWS run put its weight over D, read from the weights its checkpoint holds.

    PAWS_DATA_DIR=/work/paws-repro10k python bench/diag_run_weights.py \
        /work/paws-repro10k/runs/drawer-open-v3__paws__s0__20261221-... [more run folders]

For each run folder (a PAWS run that got past its advantage model: `checkpoints/last.pt` keeps the
weights of Eq. 5-9 it trains the policy on), the share of the weight by segment start and by
behaviour level, beside the data's own shares, with the run's n_eff and its success. The same
shares as `diag_oracle_weights.py` prints for the oracle's scores, so the two read side by side:
what the learned advantage model's weighting does against what perfect knowledge of the oracle
would do.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.diag_oracle_weights import START_BINS, shares


def run_weights(folder: Path) -> tuple[dict, np.ndarray, dict]:
    """The run's config, its per-segment weights (K,) (mean 1 over D) and their stats (n_eff...)."""
    import torch

    ckpt = folder / "checkpoints" / "last.pt"
    if not ckpt.is_file():
        raise SystemExit(f"{folder}: no checkpoints/last.pt (not a run folder, or it has not trained yet)")
    state = torch.load(ckpt, map_location="cpu", weights_only=False)
    if "weights" not in state:
        raise SystemExit(f"{folder}: its checkpoint holds no PAWS weights (another algorithm?)")
    config = json.loads((folder / "config.json").read_text())
    return config, np.asarray(state["weights"]).mean(-1), state["stats"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path, help="run folders")
    args = ap.parse_args()

    from storage import db
    from storage.datasets import get_dataset, segment_arrays

    start_edges = list(zip(START_BINS[:-1], START_BINS[1:]))
    print("start bins        ", [f"{lo}-{hi - 1}" if hi < 10**9 else f"{lo}+" for lo, hi in start_edges])
    seen: set[int] = set()
    for folder in args.runs:
        config, w, stats = run_weights(folder)
        ds = config["config"]["data"]["dataset_id"]
        with db.session() as s:
            meta = segment_arrays(get_dataset(s, ds), ())
        if len(meta["start"]) != len(w):
            raise SystemExit(f"{folder}: {len(w)} weights but dataset {ds} has {len(meta['start'])} segments "
                             "(another PAWS_DATA_DIR?)")
        summary_file = folder / "summary.json"
        summary = json.loads(summary_file.read_text()) if summary_file.is_file() else {}
        success = summary.get("eval/success_rate/max_smoothed")
        levels = sorted(set(meta["level"].tolist()))
        if ds not in seen:
            seen.add(ds)
            print(f"dataset {ds}: data by start ", shares(np.ones_like(w), meta["start"], start_edges),
                  " by level", shares(np.ones_like(w), meta["level"], [(lv, lv + 1) for lv in levels]))
        print(f"{folder.name}: n_eff {stats['train/n_eff']:.0f} ({100 * stats['train/n_eff_fraction']:.0f} % "
              f"of D), {config['algo']}, stop_on {config['config'].get('stop_on', '-')}, "
              f"labels {config['config']['data'].get('labeller') or 'all'}, success "
              f"{'-' if success is None else f'{100 * success:.1f} %'}")
        print("  weight by start ", shares(w, meta["start"], start_edges))
        print("  weight by level ", shares(w, meta["level"], [(lv, lv + 1) for lv in levels]))


if __name__ == "__main__":
    main()
