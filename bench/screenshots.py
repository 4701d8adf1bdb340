"""Screenshots of the label page and the dashboard with real data, for the README.

    .venv/bin/python -m bench.screenshots [--out bench/out/screenshots] [--steps 2000]

In a fresh data folder (a temporary one unless PAWS_DATA_DIR is set): a small door-open dataset on
the shipped checkpoints, a batch of 30 pairs with 20 % gold pairs and three labels a pair, its clips
rendered off-screen; two simulated annotators answer every pair (`ana` as the expert oracle,
`ben` at random); a PAWS run trains on the batch keeping only labellers with gold accuracy >= 0.8
(ana), and a BC run beside it. Then a real uvicorn serves the app and Debian's Chromium takes:
the label page at 1366 x 768 and 390 x 844 (a third annotator's first pair), the dashboard at both
sizes, and the labeller-quality view. It prints each labeller's gold accuracy and what the PAWS
run kept, from the store and the run folder.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import tempfile
import threading
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run"]
DESKTOP, PHONE = (1366, 768), (390, 844)


def make_data(pairs: int, steps: int) -> dict:
    """Dataset, batch with rendered clips, two simulated annotators' labels and two runs."""
    import numpy as np

    from storage import db
    from storage import labels as store
    from storage import runs as runstore
    from storage.batchspec import BatchSpec
    from storage.datasets import dataset_folder, get_dataset, load_metadata, segment_arrays
    from storage.runspec import RunSpec
    from trainer.behaviour.datasets import create_dataset
    from trainer.labelling.batches import make_batch_here
    from trainer.labelling.clips import render_batch
    from trainer.labelling.oracle import SCORE_KEYS, teacher_for
    from trainer.labelling.teachers import TeacherConfig, decide, segment_scores
    from trainer.service.train_job import create_local_run, execute

    ds = create_dataset("door-open-v3", 6, 400, seed=0, behaviour="checkpoints")
    batch, _ = make_batch_here(BatchSpec(dataset_id=ds.id, n_pairs=pairs, scheme="uniform", seed=0, size=256,
                                         gold_fraction=0.2, labels_per_pair=3))
    render_batch(batch.id)
    with db.session() as s:
        comps = store.comparisons(s, batch.id)
        meta = load_metadata(get_dataset(s, ds.id))
        folder = dataset_folder(get_dataset(s, ds.id))
    # ana answers as the expert oracle does (the best checkpoint's log-probability), ben at random;
    # written to the store directly (the label page's minimum-viewing check is the server's)
    teacher = teacher_for(meta, TeacherConfig("expert"), folder)
    with db.session() as s:
        segs = segment_arrays(get_dataset(s, ds.id), SCORE_KEYS)
    scores = segment_scores(teacher, "door-open-v3", {k: segs[k] for k in SCORE_KEYS})
    rng = np.random.default_rng(0)
    oracle = decide(scores[[c.seg_1 for c in comps]], scores[[c.seg_2 for c in comps]], teacher, rng)
    answers = {"ana": oracle, "ben": [str(x) for x in rng.choice(["left", "right", "equal"], len(comps),
                                                                  p=[0.45, 0.45, 0.1])]}
    for name, choices in answers.items():
        with db.session() as s:
            who, _ = store.create_annotator(s, name)
            store.write_labels(s, labeller_id=who.id, labels=[
                store.LabelIn(comparison_id=c.id, choice=ch, response_ms=float(rng.uniform(3500, 9000)))
                for c, ch in zip(comps, choices)])
    opts = {"steps": steps, "eval": {"every": max(steps // 8, 1), "episodes": 10}, "runtime": {"threads": 1}}
    runs = {}
    for algo, gold in (("paws", 0.8), ("bc", None)):
        run_id = create_local_run(RunSpec.make(dataset_id=ds.id, algo=algo, seed=0, batch_id=batch.id,
                                               min_gold_accuracy=gold, options=opts).to_json())
        t0 = time.monotonic()
        status = execute(run_id)
        with db.session() as s:
            row = runstore.get_run(s, run_id)
            folder = runstore.run_folder(row)
        runs[algo] = {"id": run_id, "status": status, "wall_s": round(time.monotonic() - t0),
                      "summary": json.loads(row.summary_json or "{}")}
        if gold is not None:
            runs[algo]["labellers"] = json.loads((folder / "labellers.json").read_text())
    return {"dataset": ds.id, "batch": batch.id, "runs": runs}


def serve(admin_token: str) -> tuple[str, object]:
    import uvicorn

    from server.app import create_app
    from server.settings import Settings
    from storage import paths

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    app = create_app(Settings(admin_token=admin_token, data_dir=paths.data_dir()))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    return f"http://127.0.0.1:{port}", server


def shoot(base: str, batch_id: int, admin: str, out: Path) -> list[Path]:
    from playwright.sync_api import sync_playwright

    from storage import db
    from storage.labels import create_annotator

    with db.session() as s:
        _, token = create_annotator(s, "you")
    files = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        for name, (w, h) in (("desktop", DESKTOP), ("phone", PHONE)):
            page = browser.new_page(viewport={"width": w, "height": h})
            page.goto(f"{base}/label?batch={batch_id}&token={token}")
            page.wait_for_function("document.body.dataset.ready === '1'", timeout=60_000)
            # both clips have played through once (the answer buttons are enabled then)
            page.wait_for_function("document.body.dataset.viewed === '1'", timeout=60_000)
            files.append(out / f"label-{name}.png")
            page.screenshot(path=str(files[-1]), full_page=True)
            page.close()
        for name, (w, h) in (("desktop", DESKTOP), ("phone", PHONE)):
            page = browser.new_page(viewport={"width": w, "height": h})
            page.goto(f"{base}/dashboard?token={admin}")
            page.wait_for_function("Number(document.body.dataset.quality || 0) > 0", timeout=60_000)
            page.wait_for_timeout(1500)  # the charts' first draw
            files.append(out / f"dashboard-{name}.png")
            page.screenshot(path=str(files[-1]), full_page=True)
            if name == "desktop":
                files.append(out / "labeller-quality.png")
                top = page.locator("h2", has_text="Labeller quality").bounding_box()
                bottom = page.locator("#chart-quality").bounding_box()
                page.screenshot(path=str(files[-1]), full_page=True, clip={
                    "x": 0, "y": top["y"] - 8, "width": w, "height": bottom["y"] + bottom["height"] - top["y"] + 16})
            page.close()
        browser.close()
    return files


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("bench/out/screenshots"))
    ap.add_argument("--pairs", type=int, default=30)
    ap.add_argument("--steps", type=int, default=2000, help="policy steps of the two runs")
    args = ap.parse_args()
    if not Path(CHROMIUM).exists():
        ap.error(f"needs Debian's chromium at {CHROMIUM}")
    os.environ.setdefault("PAWS_DATA_DIR", tempfile.mkdtemp(prefix="paws-shots-"))
    args.out.mkdir(parents=True, exist_ok=True)
    from trainer.sim.render import choose_backend, configure_gl

    configure_gl(choose_backend())
    from storage import db
    from storage import labels as store
    from storage.quality import labeller_quality

    made = make_data(args.pairs, args.steps)
    with db.session() as s:
        rows = store.label_rows(s, dataset_id=made["dataset"], batch_id=made["batch"])
    for q in labeller_quality(rows):
        print(f"{q['name']}: gold accuracy {q['gold_accuracy']} ({q['gold_answered']} gold answers), "
              f"kappa {q['kappa']}")
    for algo, r in made["runs"].items():
        print(f"{algo} run {r['id']}: {r['status']} in {r['wall_s']} s, success (max smoothed) "
              f"{r['summary'].get('eval/success_rate/max_smoothed')}" +
              (f", labellers {r['labellers']}" if "labellers" in r else ""))
    admin = "screenshots-admin"
    base, server = serve(admin)
    try:
        for f in shoot(base, made["batch"], admin, args.out):
            print(f"wrote {f}")
    finally:
        server.should_exit = True


if __name__ == "__main__":
    main()
