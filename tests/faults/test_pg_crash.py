"""PostgreSQL crashed (`pg_ctl stop -m immediate`) and started again while 16 annotators label
through two server processes (`bench/faults_pg.py`): the servers are not restarted, clients get
503 with `Retry-After` while it is down (nothing else: no 500, no request that hangs), labelling
resumes within seconds of the start, and every acknowledged label is stored exactly once."""

from __future__ import annotations

import pytest

from bench.faults_pg import crash_while_labelling


@pytest.mark.faults
@pytest.mark.slow
def test_labelling_survives_a_postgresql_crash_and_restart():
    c = crash_while_labelling(annotators=16, pairs=3000, warm=40, down=3.0, after=6.0)
    print(c)
    assert c["servers_alive"], c
    assert c["unexpected"] == [] and set(c["statuses"]) <= {"200", "503"}, c
    assert c["answers_503_while_down"] > 0 and c["answers_503_without_retry_after"] == 0, c
    assert c["acknowledged_after_restart"] > 0 and c["first_label_after_restart_s"] < 15, c
    assert c["acknowledged"] == c["stored"] and c["lost"] == c["not_acknowledged"] == c["duplicated"] == 0, c
