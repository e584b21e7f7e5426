"""The parts of benchmarks/server.py (the entry point), one module a concept.

- shared: paths, statistics, ports, CPU time and the machine facts the parts share;
- postgres: the benchmark's own PostgreSQL databases (create, drop, server facts);
- synthetic: the synthetic catalog (its population, rows and the bulk loader);
- process: the server subprocess the parts measure;
- search, ingest, photo: the parts (benchmarks/server_hostile.py is the hostile part);
- report: the summary, the tables and merging a run into the last results.
"""
