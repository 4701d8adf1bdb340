"""The reproduction's run matrix: which runs it plans, once each."""

from __future__ import annotations

import argparse

from experiments.repro.matrix import HELD_OUT, MAIN_ALGOS, NEFF_GRID, PAWS_FAMILY, STOP_ON_TRAIN, matrix, waiting
from experiments.repro.run import hours_left, to_go_text
from trainer.service.sweep import RunKey

TASKS = ["door-open-v3", "drawer-open-v3", "sweep-into-v3"]


def args(**kw) -> argparse.Namespace:
    base = dict(tasks=TASKS, algos=list(MAIN_ALGOS), teachers=["advantage"], teacher_seeds=[0],
                few_label_algos=["paws", "bc"], seeds=[0, 1, 2, 3, 4], pairs=500, few_pairs=50,
                ablation_task="drawer-open-v3", neff=list(NEFF_GRID), stop_on_train=True)
    return argparse.Namespace(**{**base, **kw})


def test_paws_runs_both_stopping_rules_at_both_sizes_and_bc_only_at_the_main_size():
    keys = matrix(args())
    ids = [k.id for k in keys]
    assert len(ids) == len(set(ids)) == 152
    for size in (50, 500):
        for variant in ("default", "stop=train"):
            assert sum(k.algo == "paws" and k.pairs == size and k.variant == variant for k in keys) == 15
    assert not [k for k in keys if k.algo == "bc" and k.pairs == 50]  # its 500-pair runs stand for them
    assert all(k.options == STOP_ON_TRAIN for k in keys if k.variant == "stop=train")
    # every other run of the PAWS family names the held-out rule: PAWS's defaults do not decide it
    assert all(k.options.items() >= HELD_OUT.items() for k in keys
               if k.algo in PAWS_FAMILY and k.variant != "stop=train")
    assert all(k.options == {} for k in keys if k.algo not in PAWS_FAMILY)


def decided_rows(lead: float) -> list[dict]:
    """Every pair of PAWS's two stopping rules at both sizes, Eq. 3's runs `lead` away."""
    return [{"task": t, "algo": "paws", "seed": s, "pairs": n, "variant": v, "status": "succeeded",
             "data_digest": "d", "summary": {"eval/success_rate/max_smoothed": 0.5 + (v != "default") * lead}}
            for t in TASKS for s in range(5) for n in (50, 500) for v in ("default", "stop=train")]


def test_the_neff_ablation_waits_for_the_stopping_rule_and_then_runs_paws_under_it():
    keys = matrix(args())
    ablation = [k for k in keys if "neff=" in k.variant]
    assert len(ablation) == 20 and waiting(keys, [], args()) == {k.id for k in ablation}
    assert all(k.options == {"target_neff": float(k.variant[5:]), **HELD_OUT} for k in ablation)
    for lead, variant, options in [(-0.1, "neff=0.5", {"target_neff": 0.5, **HELD_OUT}),
                                   (0.1, "stop=train,neff=0.5", {"target_neff": 0.5, **STOP_ON_TRAIN})]:
        rows = decided_rows(lead)
        keys = matrix(args(), rows)
        assert waiting(keys, rows, args()) == set()
        ablation = [k for k in keys if "neff=" in k.variant]
        state_eq3 = [k for k in keys if k.algo == "paws-state" and k.variant == "stop=train"]
        assert len(ablation) == 20 and len(keys) == 152 + len(state_eq3)
        assert [k.options for k in ablation if k.variant == variant] == [options] * 5
        # with Eq. 3 picked, PAWS-state runs under it on every task and seed, before the ablation
        assert len(state_eq3) == (15 if lead > 0 else 0)
        assert all(k.options == STOP_ON_TRAIN and k.pairs == 500 for k in state_eq3)
        assert all(keys.index(k) < keys.index(ablation[0]) for k in state_eq3)
    assert waiting(keys, [], args(stop_on_train=False)) == set()  # nothing to decide


def test_without_the_eq3_arm_no_run_stops_on_the_training_pairs():
    keys = matrix(args(stop_on_train=False))
    assert not [k for k in keys if k.variant == "stop=train"] and len(keys) == 152 - 30


def test_at_the_package_defaults_no_run_names_a_stopping_rule():
    keys = matrix(args(stop_on_train=False, package_defaults=True, teachers=[], few_label_algos=[],
                             ablation_task="", seeds=[0, 1, 2], algos=["paws", "paws-state", "bc", "cpl", "piql"]))
    assert len(keys) == 3 * 3 * 5 and {k.variant for k in keys} == {"default"}
    assert all(k.options == {} for k in keys)  # PAWS as it stands: Eq. 3 on every preference


def test_fig_3c_the_neff_ablation_at_50_preferences_at_the_package_defaults():
    """The paper's Fig. 3c: PAWS's target n_eff swept at 50 preferences on lever-pull. At the
    package's defaults the ablation names no stopping rule either (only its n_eff differs from the
    main runs it is paired with), and 0.1's point is PAWS's own few-label run."""
    keys = matrix(args(stop_on_train=False, package_defaults=True, teachers=[], few_label_algos=["paws"],
                             tasks=["lever-pull-v3"], algos=["paws"], seeds=[0, 1, 2], ablation_task="lever-pull-v3",
                             ablation_pairs=50))
    neff = [k for k in keys if "neff=" in k.variant]
    assert sorted({k.variant for k in neff}) == ["neff=0.02", "neff=0.05", "neff=0.3", "neff=0.5"]
    assert len(neff) == 12 and all(k.pairs == 50 and k.options == {"target_neff": float(k.variant[5:])} for k in neff)
    assert sorted((k.pairs, k.seed) for k in keys if k.variant == "default") == [(n, s) for n in (50, 500)
                                                                                 for s in range(3)]
    # without PAWS at 50 in the matrix, 0.1 is run as part of the ablation
    keys = matrix(args(stop_on_train=False, package_defaults=True, teachers=[], few_label_algos=[],
                             tasks=["lever-pull-v3"], algos=["paws"], seeds=[0], ablation_task="lever-pull-v3",
                             ablation_pairs=50))
    assert sorted(k.variant for k in keys if k.pairs == 50) == ["neff=0.02", "neff=0.05", "neff=0.1", "neff=0.3",
                                                                "neff=0.5"]


def test_the_time_to_go_prices_each_run_at_its_own_kind_of_finished_run():
    done = [{"algo": "paws", "variant": "default", "wall_s": 2000.0}, {"algo": "paws", "variant": "default",
                                                                      "wall_s": 1600.0},
            {"algo": "paws", "variant": "stop=train", "wall_s": 3600.0}, {"algo": "bc", "variant": "default",
                                                                          "wall_s": 400.0},
            {"algo": "bc", "variant": "default", "wall_s": float("nan")},  # a run taken over: no time
            {"algo": "bc", "variant": "default", "wall_s": 400.0, "twin_of": "x"}]
    left = [RunKey(TASKS[0], "paws", 500, 3), RunKey(TASKS[0], "paws", 500, 3, "stop=train"),
            RunKey(TASKS[0], "paws", 500, 3, "neff=0.5", {"target_neff": 0.5}),  # priced as paws
            RunKey(TASKS[0], "cpl", 500, 3)]  # no finished cpl run: the median of all
    # medians: 1800 (paws default) + 3600 (stop=train) + 2000 (any paws) + 1800 (any run) = 9200 s, 2 workers
    assert abs(hours_left(done, left, 2) - 9200 / 2 / 3600) < 1e-9
    assert hours_left([], left, 2) is None
    assert to_go_text(done, left, 2) == "4 runs to go: about 1.3 h on 2 workers at the finished runs' pace"
    assert to_go_text(done, left, 1).endswith("on 1 worker at the finished runs' pace")
    assert to_go_text(done, [], 2) == to_go_text([], left, 2) == ""
