"""`InputError`: what was asked of the store is not valid input (an unknown option, a name too
long, more pairs than the dataset has, a selection with no labels). The server answers it 422;
any other `ValueError` is a bug and answers 500. It is a `ValueError`, so callers that catch
those (the CLI, the workers) catch it too."""

from __future__ import annotations


class InputError(ValueError):
    """The request is not valid input; its message names what is wrong."""
