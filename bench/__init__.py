"""Performance benchmarks: each prints its goal lines, its figure against a raw reference measured
in the same run (`record.report`); `run_all` (`make bench`) runs them all into `bench/out/bench.md`.
Run one from the repository root: `.venv/bin/python -m bench.bench_store ...`."""
