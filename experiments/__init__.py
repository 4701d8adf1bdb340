"""The research harness: experiments run on the library's public functions, whose results are
committed beside their code.

- `repro`: the paper's reproduction (`python -m experiments.repro`), results in `experiments/repro/`;
- `active`: active query selection against uniform sampling (`python -m experiments.active`),
  results in `experiments/active/`;
- `levels`: the measured quality of the calibrated behaviour levels (`python -m experiments.levels`);
- `diagnostics`: PAWS's weighting on the oracle's own scores (`python -m experiments.diagnostics`);
- `report`: what their tables share, and writing a generated block into a documentation page.

Run them from the repository root. `make repro`, `make active-eval` and `make report` name the
arguments the committed results were made with.
"""
