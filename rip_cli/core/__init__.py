"""The foundation every layer stands on: errors, messages, defaults, option specs and checks,
bounded input (files, YAML, CSV, compressed logs) and the all-or-nothing output transaction.

Nothing here knows the pendulum; nothing here imports another layer of rip."""
