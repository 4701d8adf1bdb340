"""The FastAPI server: labelling API, clip files and the web pages (no torch, no MuJoCo here)."""
