"""The benches' protocols, one module (or package) per bench.

Each ``bench/*.py`` driver runs one of these and writes its record (``bench/results/*.json``)
through :func:`phri_intent.records.write_record`; see ``docs/architecture.md``.
"""
