"""The `paws` command line: most tests in process (the `paws` fixture, tests/cli/conftest.py), the
end-to-end ones as the real command in a subprocess (`paws_process`)."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

PAWS = [sys.executable, "-m", "cli"]


def paws_process(*args, env_dir: Path, check=True, timeout=600):
    env = dict(os.environ, PAWS_DATA_DIR=str(env_dir))
    p = subprocess.run(PAWS + list(args), capture_output=True, text=True, env=env, timeout=timeout)
    if check and p.returncode != 0:
        raise AssertionError(f"paws {args} failed ({p.returncode}): {p.stderr[-2000:]}")
    return p


def test_help_explains_options(tmp_path, paws):
    out = paws("dataset", "create", "--help", env_dir=tmp_path).stdout
    for opt in ("--task", "--episodes-per-level", "--segments", "--seed", "--segment-len",
                "--horizon", "--behaviour", "--checkpoint", "--workers"):
        assert opt in out
    out = paws("label", "oracle", "--help", env_dir=tmp_path).stdout
    for opt in ("--dataset", "--pairs", "--teacher", "--beta", "--mistake-rate", "--equal-threshold"):
        assert opt in out


def command_panel(help_text: str) -> tuple[list[tuple[str, str]], int]:
    """The command list of a group's `--help`: (name, text) per line, the name empty on the lines
    that go on with the command above; and the text column's width."""
    lines = help_text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("╭─ Commands"))
    end = next(i for i in range(start, len(lines)) if lines[i].startswith("╰"))
    body = [line[1:-1] for line in lines[start + 1:end]]
    first = body[0].split()
    col = body[0].index(first[1], body[0].index(first[0]) + len(first[0]))  # where the texts start
    return [(line[:col].strip(), line[col:].rstrip()) for line in body], len(body[0]) - col - 1


def test_command_lists_wrap_only_at_the_panel_edge(tmp_path, paws):
    """Every group's command list wraps a summary only where the next word would not fit: a
    docstring's own line breaks do not show (they broke lines mid-sentence)."""
    for group in ((), ("dataset",), ("behaviour",), ("label",), ("run",), ("annotator",), ("inspect",)):
        rows, room = command_panel(paws(*group, "--help", env_dir=tmp_path).stdout)
        assert rows[0][0] and room > 20, (group, rows)
        for (_, text), (next_name, next_text) in zip(rows, rows[1:]):
            if not next_name:  # the entry goes on: the next word did not fit on this line
                assert len(text) + 1 + len(next_text.split()[0]) > room, (group, text, next_text)


def test_every_commands_help_wraps_only_at_the_terminals_edge(tmp_path, paws):
    """A command's own description is reflowed too: within a paragraph, a line ends early only
    where the next word would not fit."""
    import typer.main

    from cli.main import app

    def leaves(command, path=()):
        subs = getattr(command, "commands", {})
        if not subs:
            yield path
        for name, sub in subs.items():
            yield from leaves(sub, (*path, name))

    checked = 0
    for path in leaves(typer.main.get_command(app)):
        out = paws(*path, "--help", env_dir=tmp_path).stdout.splitlines()
        width = max(len(line) for line in out)
        start = next(i for i, line in enumerate(out) if line.strip().startswith("Usage:")) + 1
        end = next(i for i, line in enumerate(out) if line.startswith("╭"))
        text = [line.rstrip() for line in out[start:end]]
        for line, following in zip(text, text[1:]):
            if line.strip() and following.strip():
                assert len(line) + 1 + len(following.split()[0]) > width - 1, (path, line, following)
                checked += 1
    assert checked > 10


@pytest.mark.slow
def test_create_list_show_label_export(tmp_path):
    d = tmp_path / "data"
    p = paws_process("dataset", "create", "--task", "button-press-v3", "--episodes-per-level", "2",
             "--segments", "30", "--seed", "3", env_dir=d)
    ds_id = p.stdout.strip().splitlines()[-1]
    assert ds_id == "1"
    assert "level 3: success" in p.stdout
    rows = json.loads(paws_process("dataset", "list", "--json", env_dir=d).stdout)
    assert [r["id"] for r in rows] == [1] and rows[0]["segments"] == 30
    shown = json.loads(paws_process("dataset", "show", "1", "--json", env_dir=d).stdout)
    meta = shown["metadata"]
    assert meta["format_version"] == 1 and meta["segment_len"] == 64
    assert [lvl["level"] for lvl in meta["levels"]] == [0, 1, 2, 3]
    assert meta["env_spec"]["obs_dim"] == 35 and meta["counts"]["episodes"] == 8
    assert len(shown["content_digest"]) == 64
    assert f"content digest {shown['content_digest']}" in paws_process("dataset", "show", "1", env_dir=d).stdout
    lab = paws_process("label", "oracle", "--dataset", "1", "--pairs", "10", "--teacher", "expert", env_dir=d)
    assert lab.stdout.strip().splitlines()[-1] == "1"
    again = paws_process("label", "oracle", "--dataset", "1", "--pairs", "10", "--teacher", "expert", env_dir=d)
    assert "0 new labels" in again.stdout
    out = tmp_path / "prefs.npz"
    assert paws_process("export", "--dataset", "1", "--out", str(out), "--format", "cpl",
                env_dir=d).stdout.strip().splitlines()[-1] == str(out)
    assert out.is_file()


@pytest.mark.parametrize("args, message", [
    (("dataset", "create", "--task", "door-close-v9"), "unknown task 'door-close-v9'; known tasks: button-press-v3"),
    (("dataset", "create", "--task", "door-open-v3", "--segment-len", "300"), "segment length must be in [1, horizon=250], got 300"),
    (("dataset", "create", "--task", "door-open-v3", "--episodes-per-level", "0"),
     "error: Invalid value for '--episodes-per-level': Input should be greater than or equal to 1"),
    (("dataset", "show", "42"), "no dataset with id 42"),
    (("behaviour", "train", "--task", "door-open-v3", "--confirm-episodes", "-1"),
     "error: Invalid value for '--confirm-episodes'"),
    (("label", "oracle", "--dataset", "42", "--pairs", "3"), "no dataset with id 42"),
    (("label", "oracle", "--dataset", "1"), "exactly one of --pairs"),
    (("import", "/nonexistent/export"), "not a paws export folder"),
    (("dataset", "create", "--task", "Hopper-v5", "--behaviour", "scripted"), "Hopper-v5 has no scripted expert"),
    (("dataset", "create", "--task", "door-open-v3", "--behaviour", "noisy"), "unknown behaviour 'noisy'; known: auto"),
    # usage errors: the same one line and status 2, no traceback
    (("dataset", "show", "abc"), "error: Invalid value for 'dataset_id'"),
    (("dataset", "show", "-1"), "error: No such option: -1"),
    (("dataset", "create", "--task", "door-open-v3", "--episodes-per-level", "abc"),
     "error: Invalid value for '--episodes-per-level'"),
    (("nonsense-command",), "error: No such command 'nonsense-command'"),
    (("serve", "--port", "70000"), "error: --port 70000: Input should be less than or equal to 65535"),
    # names the API refuses, job kinds that do not exist
    (("annotator", "create", ""), "error: an annotator name must not be empty"),
    (("annotator", "create", " "), "error: an annotator name must not be empty"),
    (("annotator", "create", "x" * 5000), "error: an annotator name has at most 64 characters"),
    (("annotator", "create", "a\x07b"), "error: an annotator name must not contain control characters"),
    (("worker", "--kind", "nope"), "error: Invalid value for --kind: unknown job kind 'nope'; known: render, train"),
    # the two kinds of labeller never share a name: annotators' never begin as oracle teachers' do
    (("annotator", "create", "oracle:expert:sigma=0.3"), "error: an annotator name must not begin with 'oracle:'"),
    (("annotator", "create", " Oracle:x"), "error: an annotator name must not begin with 'oracle:'"),
    # ids past 64 bits
    (("dataset", "show", "99999999999999999999999"), "error: Invalid value for 'dataset_id'"),
    (("label", "oracle", "--dataset", "1", "--batch", str(2**63)), "error: Invalid value for '--batch'"),
    (("label", "oracle", "--dataset", str(2**63), "--pairs", "2"), "error: Invalid value for '--dataset'"),
    (("label", "batch", "--dataset", str(2**63), "--pairs", "2"), "error: Invalid value for '--dataset'"),
    (("train", "--dataset", str(2**63)), "error: Invalid value for '--dataset'"),
    # integers past what the store or numpy hold, counts below one (issue 41's OverflowError cases)
    (("label", "oracle", "--dataset", "1", "--pairs", str(2**63)), "error: Invalid value for '--pairs'"),
    (("export", "--dataset", str(2**64), "--out", "x"), "error: Invalid value for '--dataset'"),
    (("export", "--dataset", "1", "--batch", str(2**64), "--out", "x"), "error: Invalid value for '--batch'"),
    (("label", "oracle", "--dataset", "1", "--pairs", "2", "--seed", str(2**63)), "error: Invalid value for '--seed'"),
    (("train", "--dataset", "1", "--seed", str(2**31)), "error: Invalid value for '--seed'"),
    (("train", "--dataset", "1", "--threads", "0"), "error: Invalid value for '--threads'"),
    (("dataset", "create", "--task", "door-open-v3", "--workers", "0"), "error: Invalid value for '--workers'"),
    (("dataset", "create", "--task", "door-open-v3", "--segments", str(2**64)), "error: Invalid value for '--segments'"),
    (("behaviour", "train", "--task", "door-open-v3", "--steps", "0"), "error: Invalid value for '--steps'"),
    (("behaviour", "status", "/nonexistent/sac-run"), "error: /nonexistent/sac-run is not a SAC run folder"),
    (("behaviour", "status"), "error: Missing argument 'FOLDER'"),
    (("behaviour", "snapshot", "/nonexistent/sac-run", "--to", "x"),
     "error: /nonexistent/sac-run holds no saved SAC state (no state/progress.json)"),
    (("run", "oracle-pipeline", "--task", "door-open-v3", "--episodes-per-level", "0"),
     "error: Invalid value for '--episodes-per-level'"),
    (("sweep", "--tasks", "door-open-v3", "--seeds", "-1"), "error: --seeds takes integers from 0 to 2147483647, got '-1'"),
    (("sweep", "--tasks", "door-open-v3", "--pairs", str(2**64)), "error: --pairs takes integers from 1 to 100000"),
    (("worker", "--poll", "0"), "error: Invalid value for '--poll'"),
    (("sweep", "--tasks", "door-open-v3", "--pairs", ""), "error: --pairs names none; give at least one"),
    (("train", "--dataset", "1", "--device", "tpu"), "error: --device takes auto, cpu, cuda or cuda:N, got 'tpu'"),
    (("train", "--dataset", "1", "--option", "runtime.device=tpu"),
     "error: option 'runtime.device' takes auto, cpu, cuda or cuda:N, got 'tpu'"),
    # a batch for the label page: the rules of storage.batchspec.BatchSpec, as POST /api/batches has them
    (("label", "batch", "--dataset", "1", "--pairs", "0"), "error: Invalid value for '--pairs'"),
    (("label", "batch", "--dataset", "1", "--pairs", "4", "--gold-fraction", "0.6"),
     "error: --gold-fraction 0.6: Input should be less than or equal to 0.5"),
    (("label", "batch", "--dataset", "1", "--pairs", "4", "--gold-fraction", "0.1"),
     "error: gold fraction 0.1 of 4 pairs is not one gold pair"),
    (("label", "batch", "--dataset", "1", "--pairs", "4", "--gold-fraction", "0.25", "--select", "uniform"),
     "error: gold_fraction goes with scheme, not with select"),
    (("label", "batch", "--dataset", "1", "--pairs", "4", "--size", "100"), "error: size must be a multiple of 16"),
    (("label", "batch", "--dataset", "1", "--pairs", "4", "--format", "avi"), "error: --format 'avi': Input should be"),
    (("label", "batch", "--dataset", "1", "--pairs", "4", "--from-labels", "2"), "error: from_labels needs select"),
    (("label", "batch", "--dataset", "1", "--pairs", "4", "--select", "entropy", "--from-labels", "0"),
     "error: --from-labels takes integers from 1"),
    (("label", "batch", "--dataset", "1", "--pairs", "4", "--instructions", " "), "error: instructions must not be empty"),
    (("label", "batch", "--dataset", "1", "--pairs", "4"), "error: no dataset with id 1"),
    # nan and inf pass every bound the option parser checks; every float option refuses them
    (("label", "oracle", "--dataset", "1", "--pairs", "3", "--sigma", "nan"), "error: --sigma nan: not a finite number"),
    (("label", "oracle", "--dataset", "1", "--pairs", "3", "--beta", "inf"), "error: --beta inf: not a finite number"),
    (("label", "oracle", "--dataset", "1", "--pairs", "3", "--mistake-rate", "nan"),
     "error: Invalid value for '--mistake-rate'"),
    (("label", "batch", "--dataset", "1", "--pairs", "4", "--fps", "-inf"), "error: --fps -inf: not a finite number"),
    # the server's address: one that cannot be listened on is refused before the server starts
    (("serve", "--host", "256.1.1.1"), "error: --host '256.1.1.1': not an address or a known host name"),
])
def test_bad_input_clear_error(data_dir, args, message, paws):
    assert message in paws(*args, check=False).error()
    assert not (data_dir / "x").exists()


def test_a_checkpoint_that_is_not_one_is_named(data_dir, tmp_path, paws):
    fake = tmp_path / "actor.pt"
    fake.write_bytes(b"not a checkpoint")
    line = paws("dataset", "create", "--task", "door-open-v3", "--episodes-per-level", "1", "--segments", "4",
                "--checkpoint", str(fake), check=False).error()
    assert line.startswith("error: no such file: ") and str(tmp_path) in line
    assert paws("dataset", "list", "--json").stdout.strip() == "[]"


def test_serve_refuses_a_port_in_use(data_dir, paws):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert f"error: cannot listen on --host '127.0.0.1' --port {port}: Address already in use" in \
            paws("serve", "--port", str(port), check=False).error()


@pytest.mark.slow
def test_killed_create_registers_nothing(tmp_path):
    env = dict(os.environ, PAWS_DATA_DIR=str(tmp_path))
    proc = subprocess.Popen(PAWS + ["dataset", "create", "--task", "drawer-open-v3",
                                    "--episodes-per-level", "40", "--segments", "100"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    # Kill it in the dangerous window: while the staged dataset folder is being written.
    deadline = time.time() + 300
    while not list((tmp_path / "tmp").glob("stage-*")) and time.time() < deadline:
        assert proc.poll() is None, "finished before it could be killed"
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert json.loads(paws_process("dataset", "list", "--json", env_dir=tmp_path).stdout) == []
    folders = tmp_path / "datasets"
    assert not folders.exists() or list(folders.iterdir()) == []
    # and the store still works: a later create registers normally
    p = paws_process("dataset", "create", "--task", "drawer-open-v3", "--episodes-per-level", "1",
             "--segments", "5", env_dir=tmp_path)
    assert p.stdout.strip().splitlines()[-1] == "1"


@pytest.mark.slow
def test_sac_checkpoints_as_behaviour_levels(tmp_path, paws):
    """A tiny SAC run on a locomotion task, its actor checkpoints as levels, and the SAC teacher."""
    from trainer.behaviour.sac import train_sac

    folder = train_sac("Hopper-v5", steps=300, checkpoint_every=150, out=tmp_path / "sac", learning_starts=100,
                       hidden=(16, 16), eval_episodes=1, batch_size=32, report=lambda msg: None)
    index = json.loads((folder / "checkpoints.json").read_text())
    assert [e["step"] for e in index] == [150, 300]
    d = tmp_path / "data"
    ckpts = [str(folder / e["path"]) for e in index]
    assert all(c.endswith(".pt") and Path(c).with_suffix(".json").is_file() for c in ckpts)
    p = paws("dataset", "create", "--task", "Hopper-v5", "--episodes-per-level", "1",
             "--segments", "8", "--checkpoint", ckpts[0], "--checkpoint", ckpts[1], env_dir=d)
    shown = json.loads(paws("dataset", "show", p.stdout.split()[-1], "--json", env_dir=d).stdout)
    assert [lvl["behaviour"]["kind"] for lvl in shown["metadata"]["levels"]] == ["sac", "sac"]
    lab = paws("label", "oracle", "--dataset", "1", "--pairs", "4", "--checkpoint", ckpts[1], env_dir=d)
    assert "4 new labels by oracle:expert:ckpt=" in lab.stdout
    # the command line: trains (resuming the folder), then reports that no levels exist yet
    run = paws("behaviour", "train", "--task", "Hopper-v5", "--steps", "300", "--checkpoint-every", "150",
               "--out", str(folder), "--learning-starts", "100", "--eval-episodes", "1", env_dir=d, check=False)
    assert run.returncode == 2 and "other settings" in run.stderr  # hidden/batch differ from the CLI's defaults


@pytest.mark.slow
def test_a_spent_budget_takes_the_nearest_levels_and_names_them(tmp_path, paws):
    """`--nearest-at-budget`: a run whose steps are spent and that has no checkpoint in a band gets the
    nearest one for it, named in the manifest and on stderr; without the flag it has no levels."""
    folder = tmp_path / "sac"
    train = ("behaviour", "train", "--task", "Hopper-v5", "--steps", "400", "--checkpoint-every", "100",
             "--out", str(folder), "--learning-starts", "50", "--eval-episodes", "1", "--confirm-episodes", "0")
    paws(*train, env_dir=tmp_path)  # a real run; then its checkpoint evaluations as a run short of L2's band
    index = json.loads((folder / "checkpoints.json").read_text())
    assert [e["step"] for e in index] == [100, 200, 300, 400]
    [status] = json.loads(paws("behaviour", "status", str(folder), "--json", env_dir=tmp_path).stdout)
    assert (status["task"], status["step"], status["steps"], status["checkpoints"]) == ("Hopper-v5", 400, 400, 4)
    assert status["best"]["mean_return"] == max(e["mean_return"] for e in index)
    assert status["steps_per_s"] > 0 and status["eta_s"] == 0 and status["return_target"] == 637
    for e, r in zip(index, (10.0, 300.0, 500.0, 1000.0)):  # 1 %, 30 %, 50 % and 100 % of the best return
        e["mean_return"] = r
    (folder / "checkpoints.json").write_text(json.dumps(index))
    (folder / "manifest.json").unlink(missing_ok=True)
    run = paws(*train, env_dir=tmp_path)
    assert "no behaviour levels yet" in run.stderr and not (folder / "manifest.json").exists()
    [status] = json.loads(paws("behaviour", "status", str(folder), "--json", env_dir=tmp_path).stdout)
    assert "levels" not in status and "return share in [0.60, 0.80] after step 200" in status["missing"]
    assert [(lvl["step"], lvl["outside_band"]) for lvl in status["nearest"]] == [
        (100, False), (200, False), (300, True), (400, False)]
    assert not status["manifest"] and status["target_reached"]  # 1000 against 637
    run = paws(*train, "--passed-after", "100", env_dir=tmp_path)  # the last 100 steps are above L2's band
    manifest = json.loads((folder / "manifest.json").read_text())
    assert [lvl["step"] for lvl in manifest["levels"]] == [100, 200, 300, 400]
    assert [e["level"] for e in manifest["exceptions"]] == [2] and "the run passed the band: every checkpoint of " \
        "its last 100 steps is above it" in manifest["exceptions"][0]["why"]
    run = paws(*train, "--nearest-at-budget", env_dir=tmp_path)
    manifest = json.loads((folder / "manifest.json").read_text())
    assert [(lvl["step"], lvl["return_share"]) for lvl in manifest["levels"]] == [
        (100, 0.01), (200, 0.3), (300, 0.5), (400, 1.0)]
    assert [e["level"] for e in manifest["exceptions"]] == [2]
    assert "L2 is outside its band: no checkpoint's return share in [0.60, 0.80] after L1 within 400 steps" in run.stderr
    text = paws("behaviour", "status", str(folder), env_dir=tmp_path).stdout
    assert "Hopper-v5 (seed 0, " in text and "step 400 of 400, 4 checkpoints" in text
    assert "nearest (share of the best return, * outside its band): L0 100 1%  L1 200 30%  L2 300 50%*  L3 400 100%" in text
    assert "manifest written" in text


def test_missing_or_corrupt_dataset_folder(dataset, tmp_path, paws):
    import shutil

    from storage import db
    from storage.datasets import dataset_folder, get_dataset

    with db.session() as s:
        folder = dataset_folder(get_dataset(s, dataset))
    d = Path(os.environ["PAWS_DATA_DIR"])
    (folder / "segments.npz").write_bytes(b"garbage")
    p = paws("label", "oracle", "--dataset", str(dataset), "--pairs", "3", env_dir=d, check=False)
    assert p.returncode == 2 and "cannot read array file" in p.stderr
    shutil.rmtree(folder)
    p = paws("dataset", "show", str(dataset), env_dir=d, check=False)
    assert p.returncode == 2 and "is missing" in p.stderr
    p = paws("export", "--dataset", str(dataset), "--out", str(tmp_path / "x"), env_dir=d, check=False)
    assert p.returncode == 2 and not (tmp_path / "x").exists()
    # the registry itself is untouched
    assert [r["id"] for r in json.loads(paws("dataset", "list", "--json", env_dir=d).stdout)] == [dataset]


def test_train_checks_its_options_and_labels_before_creating_a_run(dataset, paws):
    from storage import db
    from storage import labels as store
    from storage import runs as runstore
    from storage.models import Dataset

    with db.session() as s:
        other = Dataset(name="other", task="door-open-v3", path="datasets/other", segment_len=64,
                        horizon=250, n_episodes=1, n_segments=4, seed=0)
        s.add(other)
        s.flush()
        theirs = store.create_batch(s, dataset_id=other.id, pairs=[(0, 1)], scheme="sparse", seed=0,
                                    name="theirs").id
    d = Path(os.environ["PAWS_DATA_DIR"])
    ds = str(dataset)
    for args, message in [
        (("--batch", "999"), "error: no batch with id 999"),
        (("--batch", str(theirs)), f"error: batch {theirs} is not a batch of dataset {dataset}"),
        (("--labeller", "nobody"), "error: no labeller named 'nobody'"),
        (("--steps", "0"), "error: Invalid value for '--steps'"),
        (("--option", "no_such_option=1"), "error: unknown option 'no_such_option'"),
        (("--option", "eval.every=often"), "error: option 'eval.every' must be an integer"),
    ]:
        p = paws("train", "--dataset", ds, *args, env_dir=d, check=False)
        assert p.returncode == 2, (args, p.stderr)
        assert message in p.stderr and "Traceback" not in p.stderr, (args, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1, (args, p.stderr)
    with db.session() as s:
        assert runstore.list_runs(s) == []
    p = paws("label", "oracle", "--dataset", ds, "--batch", str(theirs), env_dir=d, check=False)
    assert p.returncode == 2 and f"error: batch {theirs} is not a batch of dataset {dataset}" in p.stderr
    with db.session() as s:
        assert store.count_labels(s, theirs) == {"left": 0, "right": 0, "equal": 0, "skip": 0}


def test_label_batch_and_import_refuse_bad_input_and_create_nothing(dataset, tmp_path, paws):
    import csv
    import shutil

    from storage import db
    from storage.datasets import dataset_folder, get_dataset

    d = Path(os.environ["PAWS_DATA_DIR"])
    p = paws("label", "batch", "--dataset", str(dataset), "--pairs", "3", "--camera", "nope", env_dir=d, check=False)
    assert "error: --camera 'nope': Input should be 'default', 'free', 'corner'" in p.error()
    p = paws("label", "batch", "--dataset", str(dataset), "--pairs", "3", "--camera", "track", env_dir=d, check=False)
    assert "error: task door-open-v3 has no camera 'track'; cameras: " in p.error()
    paws("label", "oracle", "--dataset", str(dataset), "--pairs", "3", env_dir=d)
    out = tmp_path / "exp"
    paws("export", "--dataset", str(dataset), "--out", str(out), env_dir=d)
    with open(out / "labels.csv", newline="") as f:
        rows = list(csv.reader(f))
    rows[2][rows[0].index("seg_1")] = "999"
    with open(out / "labels.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)
    other = tmp_path / "other"
    p = paws("import", str(out), env_dir=other, check=False)
    assert p.returncode == 2 and p.stderr.startswith("error: ") and "line 3: seg_1 999 is outside" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert json.loads(paws("dataset", "list", "--json", env_dir=other).stdout) == []
    with db.session() as s:
        shutil.rmtree(dataset_folder(get_dataset(s, dataset)))
    p = paws("label", "batch", "--dataset", str(dataset), "--pairs", "3", env_dir=d, check=False)
    assert p.returncode == 2 and "is missing" in p.stderr, p.stderr
    shown = json.loads(paws("dataset", "list", "--json", env_dir=d).stdout)
    assert [r["id"] for r in shown] == [dataset]
    with db.session() as s:
        from storage.labels import list_batches

        assert len(list_batches(s, dataset)) == 1  # the oracle's, nothing from the refused commands


def test_export_minari_without_the_extra_names_it(dataset, tmp_path, paws, monkeypatch):
    monkeypatch.setitem(sys.modules, "minari", None)  # `import minari` fails as where it is not installed
    out = tmp_path / "m"
    line = paws("export", "--dataset", str(dataset), "--out", str(out), "--format", "minari", check=False).error()
    assert line == 'error: this needs minari, which is not installed: pip install "paws-studio[minari]"'
    assert not out.exists()


def test_train_on_a_corrupt_dataset_stores_no_run(dataset, paws):
    from storage import db
    from storage import runs as runstore
    from storage.datasets import dataset_folder, get_dataset

    with db.session() as s:
        (dataset_folder(get_dataset(s, dataset)) / "segments.npz").write_bytes(b"garbage")
    assert "cannot read array file" in paws("train", "--dataset", str(dataset), check=False).error()
    with db.session() as s:
        assert runstore.list_runs(s) == []


def test_an_oracle_name_held_by_a_human_fails_before_any_batch(dataset, paws):
    """A store from before annotators' names were kept apart may hold a human called as a teacher:
    `label oracle` for that teacher says so and draws no batch."""
    from storage import db
    from storage import labels as store
    from storage.datasets import dataset_folder, get_dataset, load_metadata
    from storage.models import Labeller
    from trainer.labelling.oracle import teacher_for
    from trainer.labelling.teachers import TeacherConfig

    with db.session() as s:
        ds = get_dataset(s, dataset)
        name = teacher_for(load_metadata(ds), TeacherConfig("expert"), dataset_folder(ds)).labeller_name()
        s.add(Labeller(name=name, kind="human", token_hash="x"))
        s.commit()
    line = paws("label", "oracle", "--dataset", str(dataset), "--pairs", "5", check=False).error()
    assert line == f"error: labeller {name!r} exists and is a human labeller, not an oracle"
    with db.session() as s:
        assert store.list_batches(s, dataset) == []
    paws("label", "oracle", "--dataset", str(dataset), "--pairs", "5", "--teacher", "return")  # another teacher works


def test_label_batch_with_gold_pairs_chosen_here(dataset, paws):
    from storage import db
    from storage import jobs as jobstore
    from storage import labels as store

    p = paws("label", "batch", "--dataset", str(dataset), "--pairs", "10", "--gold-fraction", "0.2", "--scheme",
             "uniform", "--size", "64", "--instructions", "  Which arm opens the door?  ")
    batch_id = int(p.stdout.strip().splitlines()[-1])
    assert "render job" in p.stdout and "batch human-uniform-10-s0-gold20-64px-i" in p.stdout
    with db.session() as s:
        b = store.get_batch(s, batch_id)
        assert b.status == "ready" and b.instructions == "Which arm opens the door?" and b.min_viewing
        assert sum(c.gold is not None for c in store.comparisons(s, batch_id)) == 2
        assert [j.kind for j in jobstore.list_jobs(s)] == ["render"]


def test_label_batch_wait_renders_here_and_takes_the_job_off_the_queue(dataset, paws):
    from storage import db
    from storage import jobs as jobstore
    from storage.clips import clip_counts

    p = paws("label", "batch", "--dataset", str(dataset), "--pairs", "2", "--size", "64", "--wait")
    batch_id = int(p.stdout.strip().splitlines()[-1])
    assert "rendered 4 clips, 0 failed" in p.stdout
    with db.session() as s:
        assert clip_counts(s, batch_id=batch_id) == {"pending": 0, "rendered": 4, "failed": 0}
        assert [(j.kind, j.status) for j in jobstore.list_jobs(s)] == [("render", "cancelled")]


def test_sweep_reads_its_option_overrides_past_the_empty_list_checks(data_dir, paws):
    """--option survives the checks that every list names something: the command gets as far as
    comparing pairs with segments (a later check) instead of failing on the overrides."""
    r = paws("sweep", "--tasks", "door-open-v3", "--pairs", "600", "--segments", "1000", "--option", "policy.steps=10",
             check=False)
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1] == \
        "error: 600 sparse pairs need at least 1200 segments, got 1000"
