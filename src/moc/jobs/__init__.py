"""The application layer: the jobs the CLI, the fleet and the benchmarks run.

Each job opens a Station of a robot backend by name (moc.robot.open_station), runs tasks on
its Robot and Operator, and reports; truth, where the backend has it, is read only to report.
"""
