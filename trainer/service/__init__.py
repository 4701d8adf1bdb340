"""The trainer service: the worker that claims queued jobs from the store, the job handlers
(render, train) and the oracle pipeline."""
