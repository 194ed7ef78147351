"""One module per command where a command needs more than one core call: paths in, typed
results out. Above every core layer, below the CLI."""
