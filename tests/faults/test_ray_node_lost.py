"""A Ray node lost in the middle of a sweep (`bench/faults_ray.py`): two Ray nodes on this machine,
`paws sweep --address` of four short runs, the second node killed with SIGKILL while a run trains
on it. Every run ends `succeeded`, the lost node's run resumes from its checkpoint (its first
logged step after the loss is past 0), no metric row is stored twice, the sweep's table is whole,
and a second start submits nothing."""

from __future__ import annotations

import pytest

from bench.faults_ray import lose_a_node

pytest.importorskip("ray")  # the `ray` command of the cluster's nodes comes with it


@pytest.mark.faults
@pytest.mark.slow
def test_a_sweep_survives_a_lost_ray_node():
    c = lose_a_node(steps=1500, kill_after=300, seeds=4)
    print(c)
    assert c["runs_planned"] == c["runs_started"] == c["runs_succeeded"] == c["runs_at_total_steps"] == 4, c
    assert c["runs_in_store"] == 4, c  # nothing made twice
    assert c["lost_node_processes_killed"] > 0 and c["runs_on_lost_node"], c
    for run in c["runs_on_lost_node"]:
        first = run["first_step_logged_after_loss"]
        # from its checkpoint (every 50 steps, saved after each point), not from 0
        assert first is not None and 0 < first <= run["last_step_logged_before_loss"] + 50, c
    assert c["duplicated_metric_rows"] == 0, c
    assert c["table_rows"] == 4 and c["table_statuses"] == {"succeeded": 4}, c
    assert c["first_start_rc"] == c["second_start_rc"] == 0, c
    assert c["second_start_submitted"] == 0, c
    assert c["second_start_table_rows"] == 4 and c["second_start_statuses"] == {"succeeded": 4}, c
