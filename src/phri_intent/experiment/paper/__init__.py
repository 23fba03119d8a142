"""The paper's reproduction (``phri-intent reproduce``).

Algorithm 1, the transfer cases, the controller comparison, the forecast-value grid, their
claims and ``results.json``; see ``docs/architecture.md``.
"""
