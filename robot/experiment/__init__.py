"""The hypothesize-test-debug experiment built on the tester: methods, the loop, the planner and diagnoser,
the episode store, worker processes, metrics, reports, the pipeline, and testing logged plan files."""
