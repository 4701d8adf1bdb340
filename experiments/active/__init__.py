"""The active-selection evaluation (`run`) and its results: `results.json` (a row per dataset,
seed, scheme and size), `results.md` and `accuracy_vs_preferences.png`."""
