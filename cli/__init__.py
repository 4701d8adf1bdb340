"""The `paws` command line."""
