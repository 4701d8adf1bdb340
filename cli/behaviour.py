"""`paws behaviour train` and `status` (alias `paws sac ...`) and `paws calibrate`: the behaviour levels, from
SAC checkpoints or the degraded scripted expert."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from cli import options as opt
from cli.common import CliError, emit, progress

app = typer.Typer(help="Train SAC behaviour policies (checkpoints become behaviour levels).",
                  no_args_is_help=True)


def calibrate_cmd(
    task: Annotated[Optional[list[str]], typer.Option(help="Task to calibrate (repeat); default all ten MetaWorld tasks.")] = None,
    episodes: Annotated[int, opt.count("Episodes per grid point of p.")] = 48,
    horizon: Annotated[int, opt.count("Episode length.")] = 250,
    write: Annotated[bool, typer.Option(help="Store the result in trainer/behaviour/calibration.json.")] = False,
) -> None:
    """Measure the degraded expert's success over p and choose p for each quality level."""
    from trainer.behaviour import calibrate as cal
    from trainer.sim.envs import METAWORLD_TASKS, check_task

    tasks = task or list(METAWORLD_TASKS)
    for t in tasks:
        check_task(t)
    table = cal.load_table()
    for t in tasks:
        bar, tick = progress(len(cal.P_GRID) * episodes, f"calibrate {t}")
        with bar:
            entry = cal.calibrate(t, horizon=horizon, episodes=episodes, progress=tick)
        table[t] = entry
        typer.echo(f"{t}: p_random {entry['p_random']}  success over p {entry['success']}")
    if write:
        cal.CALIBRATION_FILE.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
        typer.echo(f"wrote {cal.CALIBRATION_FILE}")


@app.command("train")
def sac_train_cmd(
    task: Annotated[str, typer.Option(help="Task name.")],
    steps: Annotated[int, opt.count("Environment steps.")] = 150_000,
    checkpoint_every: Annotated[int, opt.count("Save and evaluate the actor every this many steps.")] = 2_500,
    out: Annotated[Optional[Path], typer.Option(help="Run folder (default: data folder sac/<task>-s<seed>); "
                                                     "a folder with saved state is resumed.")] = None,
    seed: Annotated[int, opt.seed()] = 0,
    eval_episodes: Annotated[int, opt.count("Stochastic evaluation episodes per checkpoint.")] = 50,
    learning_starts: Annotated[int, opt.count("Random steps before learning.", low=0)] = 2_500,
    demo_episodes: Annotated[int, opt.count("Scripted-expert episodes in the demo buffer (MetaWorld).", low=0)] = 25,
    confirm_episodes: Annotated[int, opt.count(
        "Measure each selected level again over this many fresh episodes and select again until the four "
        "are confirmed in their bands (0: select on the checkpoint evaluations alone).", low=0)] = 200,
    ship: Annotated[bool, typer.Option(help="Copy the selected levels to trainer/behaviour/checkpoints/<task>/.")] = False,
    until_levels: Annotated[bool, typer.Option(
        help="Stop before --steps once four levels are found and confirmed (and, on locomotion, the best return "
             "reaches --return-target); a candidate that fails its confirmation lets training go on.")] = True,
    return_target: Annotated[Optional[float], typer.Option(
        help="Locomotion: the best return the run must reach before it stops early (default: the best method's "
             "return in the paper's Table 2: HalfCheetah 1630, Hopper 637, Walker2d 1023).")] = None,
    passed_after: Annotated[int, opt.count(
        "A band below the top one that every checkpoint of the last this many steps scores above counts as passed: "
        "the run stops once the other levels are found and confirmed, and takes the nearest checkpoint for it "
        "(named in the manifest's exceptions). 0: off.", low=0)] = 0,
    nearest_at_budget: Annotated[bool, typer.Option(
        help="Once --steps are spent without four levels in their bands, take the four checkpoints in training "
             "order, each at least as good as the one below, nearest their bands (confirmed as in-band ones; the "
             "manifest's exceptions name each level outside its band).")] = False,
) -> None:
    """Train (or resume) SAC on a task, evaluating checkpoints; then pick four levels, confirm them and
    write manifest.json."""
    from trainer.behaviour.levels import RETURN_TARGETS, LevelsNotFound, levels_found, load_confirmations, write_manifest
    from trainer.behaviour.levels import ship as ship_levels
    from trainer.behaviour.sac import default_folder, train_sac
    from trainer.sim.envs import METAWORLD_TASKS, check_task

    check_task(task)
    if return_target is not None and task in METAWORLD_TASKS:
        raise CliError(f"--return-target is for locomotion tasks, not {task}")
    folder = out or default_folder(task, seed)
    target = return_target if return_target is not None else RETURN_TARGETS.get(task)
    stop = levels_found(task, min_episodes=min(eval_episodes, 50), min_step=learning_starts,
                        confirmed=lambda: load_confirmations(folder), return_target=target,
                        passed_after=passed_after) if until_levels else None
    command = " ".join(["paws", *sys.argv[1:]])
    while True:
        folder = train_sac(task, steps=steps, checkpoint_every=checkpoint_every, out=folder, seed=seed,
                           learning_starts=learning_starts, eval_episodes=eval_episodes, demo_episodes=demo_episodes,
                           stop=stop)
        step = json.loads((folder / "state" / "progress.json").read_text())["step"]
        try:
            manifest = write_manifest(folder, command, min_episodes=min(eval_episodes, 50),
                                      confirm_episodes=confirm_episodes, report=lambda m: typer.echo(m, err=True),
                                      closest=nearest_at_budget and step >= steps, passed_after=passed_after)
        except LevelsNotFound as e:
            if stop is not None and step < steps:  # stopped on candidates that failed confirmation
                typer.echo(f"training on from step {step}: {e}", err=True)
                continue
            typer.echo(f"no behaviour levels yet: {e}", err=True)
        else:
            for lvl in manifest["levels"]:
                typer.echo(f"L{lvl['level']}: step {lvl['step']} success {lvl['success_rate']:.2f} "
                           f"return {lvl['mean_return']:.1f} over {lvl['eval_episodes']} episodes ({lvl['path']})")
            for exc in manifest.get("exceptions", []):
                typer.echo(f"L{exc['level']} is outside its band: {exc['why']}", err=True)
            if ship:
                typer.echo(f"shipped to {ship_levels(folder)}")
        break
    typer.echo(str(folder))


@app.command("status")
def sac_status_cmd(
    folders: Annotated[list[Path], typer.Argument(metavar="FOLDER", help="SAC run folders (each a `--out` of `paws behaviour train`).",
                                                  show_default=False)],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Where SAC runs stand, read from their folders (a run may be training now): step and budget, pace,
    the best checkpoint, the levels found so far or the band still missing, and whether they are written."""
    from trainer.behaviour.levels import run_status

    try:
        runs = [run_status(f) for f in folders]
    except FileNotFoundError as e:
        raise CliError(str(e)) from None
    emit(runs, as_json, "\n".join(status_text(r) for r in runs))


@app.command("snapshot")
def sac_snapshot_cmd(
    folder: Annotated[Path, typer.Argument(metavar="FOLDER", help="A SAC run folder (an `--out` of `paws behaviour train`).",
                                           show_default=False)],
    to: Annotated[Path, typer.Option("--to", help="The snapshot folder to write (replaced).")],
) -> None:
    """Write a run's state without its replay buffers, with only the actors its levels may still take: a
    few MB that can be committed and carried to another machine, where `paws behaviour train --out` on a
    copy resumes the run (its buffer refilled by the current policy first; the manifest says so). The
    run may be training meanwhile."""
    from trainer.behaviour.levels import snapshot

    try:
        r = snapshot(folder, to)
    except (FileNotFoundError, ValueError, RuntimeError) as e:
        raise CliError(str(e)) from None
    size = sum(f.stat().st_size for f in to.rglob("*") if f.is_file())
    typer.echo(f"{to}: step {r['step']}, {len(r['kept'])} actors kept, {r['dropped']} left out, "
               f"{size / 1e6:.1f} MB")


def status_text(r: dict) -> str:
    """A run's status in a few lines."""
    key = r["score"]
    lines = [f"{r['task']} (seed {r['seed']}, {r['folder']}): step {r['step']} of {r['steps']}, "
             f"{r['checkpoints']} checkpoints, {r['wall_s'] / 3600:.1f} h of training"]
    if "steps_per_s" in r and not r["manifest"]:
        lines[0] += f"; {r['steps_per_s']:.1f} steps/s lately, {r['eta_s'] / 3600:.1f} h to the budget"
    if "best" in r:
        b = r["best"]
        best = (f"success {b['success_rate']:.0%}, return {b['mean_return']:.0f}" if key == "success_rate"
                else f"return {b['mean_return']:.0f}")
        if "return_target" in r:
            best += f" (target {r['return_target']:.0f}: {'reached' if r['target_reached'] else 'not reached'})"
        lines.append(f"  best: {best} at step {b['step']} over {b['episodes']} episodes")

    def levels(lv: list[dict]) -> str:
        return "  ".join(f"L{x['level']} {x['step']} {x[key]:.0%}{'*' if x['outside_band'] else ''}"
                         f"{' (confirmed)' if x['confirmed'] else ''}" for x in lv)

    what = "success" if key == "success_rate" else "share of the best return"
    if "levels" in r:
        lines.append(f"  levels ({what}): {levels(r['levels'])}")
    else:
        lines.append(f"  not four levels in their bands: {r['missing']}")
        if "nearest" in r:
            lines.append(f"  nearest ({what}, * outside its band): {levels(r['nearest'])}")
    lines.append(f"  {r['confirmed']} checkpoints confirmed; manifest {'written' if r['manifest'] else 'not written'}")
    return "\n".join(lines)


def register(root: typer.Typer) -> None:
    root.add_typer(app, name="behaviour")
    root.add_typer(app, name="sac", hidden=True)  # the old name, an alias
    root.command("calibrate")(calibrate_cmd)
