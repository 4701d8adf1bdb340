"""Summary metrics (max of the 8-point moving average and the last point) and the Tracker's curves."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from trainer.learn.data import OfflineData
from trainer.learn.evaluation import EvalConfig, moving_average, summarise
from trainer.learn.metrics import Tracker
from trainer.learn.policy import PolicyConfig, PolicyFitter, RuntimeConfig

# Ten points: the maximum point (1.0 at index 8) and the last (0.0) both differ from the best window.
CURVE = [0.0, 0.25, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 1.0, 0.0]
# The three windows of 8:  [0..7] (0 + 0.25 + 6 x 0.5) / 8 = 3.25 / 8 = 0.40625
#                          [1..8] (0.25 + 6 x 0.5 + 1) / 8 = 4.25 / 8 = 0.53125
#                          [2..9] (6 x 0.5 + 1 + 0)  / 8 = 4.0 / 8  = 0.5
WINDOWS = [0.40625, 0.53125, 0.5]


def test_moving_average_by_hand():
    assert moving_average(CURVE, 8).tolist() == pytest.approx(WINDOWS)
    # window 3 over (1, 2, 3, 4): (2, 3)
    assert moving_average([1.0, 2.0, 3.0, 4.0], 3).tolist() == pytest.approx([2.0, 3.0])


def test_summarise_max_of_moving_average_differs_from_max_point_and_last():
    s = summarise(CURVE, 8)
    assert s["max_smoothed"] == pytest.approx(0.53125)
    assert s["last"] == 0.0
    assert max(CURVE) == 1.0 and s["max_smoothed"] != max(CURVE)
    assert summarise(CURVE) == s  # the default window is 8
    assert EvalConfig().window == 8


def test_summarise_eight_points_is_their_mean():
    curve = [0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]  # one window: 3 / 8
    s = summarise(curve, 8)
    assert s["max_smoothed"] == pytest.approx(0.375) and s["last"] == 1.0


@pytest.mark.parametrize("curve, mean", [
    ([0.2, 0.6, 1.0], 0.6),  # fewer than 8 points: one window over all of them, (0.2 + 0.6 + 1.0) / 3
    ([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.7], 0.1),  # 7 points: 0.7 / 7, not the maximum 0.7
    ([0.4], 0.4),  # a single point is its own average
])
def test_summarise_short_curves_average_every_point(curve, mean):
    assert moving_average(curve, 8).tolist() == pytest.approx([mean])
    s = summarise(curve, 8)
    assert s["max_smoothed"] == pytest.approx(mean)
    assert s["last"] == curve[-1]


def test_summarise_empty_curve_is_nan():
    s = summarise([], 8)
    assert math.isnan(s["max_smoothed"]) and math.isnan(s["last"])
    assert len(moving_average([], 8)) == 0


def test_tracker_curves_keep_order_and_drop_bad_values():
    t = Tracker()
    t.log(10, {"eval/success_rate": 0.5, "eval/return": 3})
    t.log(20, {"eval/success_rate": float("nan"), "eval/return": float("inf")})  # dropped
    t.log(30, {"eval/success_rate": 0.25, "train/x": None})  # None dropped
    assert t.curve("eval/success_rate") == [0.5, 0.25]
    assert t.curve("eval/return") == [3.0]
    assert t.history["eval/success_rate"] == [(10, 0.5), (30, 0.25)]
    assert t.curve("missing") == []
    assert "train/x" not in t.history


def test_tracker_writes_and_rereads_its_history(tmp_path):
    t = Tracker(tmp_path / "run")
    t.log(1, {"a": 1.0})
    t.log(2, {"a": 2.0, "b": 5.0})
    lines = [json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert lines == [{"step": 1, "a": 1.0}, {"step": 2, "a": 2.0, "b": 5.0}]
    again = Tracker(tmp_path / "run")
    assert again.curve("a") == [1.0, 2.0] and again.curve("b") == [5.0]
    # no checkpoint yet: loading drops every point (the run starts over)
    assert again.load_checkpoint() is None
    assert again.curve("a") == []


def test_a_point_the_store_refuses_is_not_written_to_the_run_folder(tmp_path):
    """A holder that lost its run finds out at the store's write (the sink raises): it must then
    append nothing to metrics.jsonl, which the new holder rewrote when it resumed."""

    class Lost(Exception):
        pass

    stored: list[int] = []

    def sink(step: int, values: dict[str, float]) -> None:
        if step > 1:
            raise Lost(f"step {step}: the run's job is another process's")
        stored.append(step)

    t = Tracker(tmp_path / "run", sink=sink)
    t.log(1, {"a": 1.0})
    with pytest.raises(Lost):
        t.log(2, {"a": 2.0})
    assert stored == [1] and t.curve("a") == [1.0]
    assert (tmp_path / "run" / "metrics.jsonl").read_text().splitlines() == [json.dumps({"step": 1, "a": 1.0})]


def test_fitter_summary_reports_max_smoothed_and_last_of_the_eval_curves():
    obs = np.zeros((2, 3, 2), dtype=np.float32)
    empty = {"seg_1": np.zeros(0, dtype=np.int64), "seg_2": np.zeros(0, dtype=np.int64),
             "label": np.zeros(0, dtype=np.float32)}
    data = OfflineData(task="door-open-v3", obs=obs, action=obs.copy(), train=dict(empty), val=dict(empty),
                       n_labels=0)
    torch.manual_seed(0)
    tracker = Tracker()
    fitter = PolicyFitter(data, PolicyConfig(hidden=4, depth=1), EvalConfig(window=8),
                          RuntimeConfig(device="cpu", threads=1), tracker, torch.device("cpu"), seed=0,
                          total_steps=10)
    for i, v in enumerate(CURVE):
        tracker.log(i + 1, {"eval/success_rate": v, "eval/return": 10 * v})
    fitter.step = 10
    res = fitter.finish({"train/n_eff": 3.0})
    s = res.summary
    assert s["eval/success_rate/max_smoothed"] == pytest.approx(0.53125)
    assert s["eval/success_rate/last"] == 0.0
    assert s["eval/return/max_smoothed"] == pytest.approx(5.3125)
    assert s["eval/return/last"] == 0.0
    assert s["train/n_eff"] == 3.0 and s["steps"] == 10


def test_non_finite_values_of_any_number_type_are_dropped(tmp_path):
    import json

    import numpy as np
    import torch

    from trainer.learn.metrics import Tracker

    t = Tracker(tmp_path)
    t.log(1, {"a": np.float32("nan"), "b": torch.tensor(float("inf")), "c": np.float64(2.0)})
    assert t.history == {"c": [(1, 2.0)]}
    assert json.loads((tmp_path / "metrics.jsonl").read_text()) == {"step": 1, "c": 2.0}
