"""Benchmarks of robotino_gym: ``python -m benchmarks.run``, ``python -m benchmarks.soak``,
``python -m benchmarks.plan_task``."""
