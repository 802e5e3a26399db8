"""One run from start to end: the plan, the chunks through compute into the store, progress, the
run's log, Ctrl-C / SIGTERM, the Ray backend."""
