"""The tester: plans, the ordered stages that judge them, the tester that runs the stages over a batch, and
the top-down rendering of its verdicts."""
