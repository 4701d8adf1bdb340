"""The label store (SQLite through SQLModel) and the data folder's array files.

Imports nothing of ours; the server and the trainer both build on it.
"""
