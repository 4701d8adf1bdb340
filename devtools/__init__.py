"""What the tests and the benchmarks share that belongs to neither: a throwaway PostgreSQL cluster
(`pgcluster`). It imports none of the project's packages (`tests/test_architecture.py`)."""
