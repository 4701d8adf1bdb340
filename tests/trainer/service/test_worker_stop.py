"""A `paws worker` stopped by Ctrl-C or SIGTERM stops without a traceback, also where the interrupt
cut a database call short and the driver raised its own error about the connection."""

from __future__ import annotations

import logging

import pytest

from trainer.service import worker


def _error_while_stopping() -> RuntimeError:
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise RuntimeError("the connection was closed in the middle of an operation")  # noqa: B904
    except RuntimeError as e:
        return e


def test_an_error_raised_while_an_interrupt_is_handled_is_a_stop():
    assert worker.interrupted(_error_while_stopping())
    wrapped = RuntimeError("outer")
    wrapped.__cause__ = _error_while_stopping()
    assert worker.interrupted(wrapped)
    assert not worker.interrupted(RuntimeError("a bug"))


def test_the_worker_loop_logs_a_stop_and_raises_a_real_failure(monkeypatch, caplog):
    def stopping(*a, **kw):
        raise _error_while_stopping()

    monkeypatch.setattr(worker, "run_worker", stopping)
    with caplog.at_level(logging.INFO, logger=worker.log.name):
        worker.main_loop()
    assert "worker stopped (RuntimeError while stopping)" in caplog.text

    def failing(*a, **kw):
        raise RuntimeError("a bug")

    monkeypatch.setattr(worker, "run_worker", failing)
    with pytest.raises(RuntimeError, match="a bug"):
        worker.main_loop()
