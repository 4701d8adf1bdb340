"""The reproduction (`run`) and its results: `plan.json` (every run's dataset, batch and run id),
`results.json` (a row per finished run), `results.md`, the plots, `stop_rule.json` (the
pre-registered stopping rule's verdict) and `superseded.json` (rows taken out and run again)."""
