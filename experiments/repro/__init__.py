"""The reproduction and its results: `plan.json` (every run's dataset, batch and run id),
`results.json` (a row per finished run), `results.md`, the plots, `stop_rule.json` (the
pre-registered stopping rule's verdict) and `superseded.json` (rows taken out and run again).

The code, in the order a start goes through it:
- `run`: the command (`python -m experiments.repro`): it plans, runs and reports, resumably;
- `matrix`: which runs, in which order, with which options;
- `pairing`: which runs a table pairs (task, seed, one dataset) and which stand for PAWS (the
  pre-registered stopping rule);
- `tables` (MetaWorld: success, Table 1 and 5) and `locomotion` (return, Table 2): the tables;
- `page`: results.md and the page's blocks from those tables; `plots`: the figures;
- `paper`: the paper's numbers beside ours."""
