"""The experiments: the paper's reproduction and the benches' protocols.

:mod:`.paper` holds ``phri-intent reproduce``, :mod:`.protocols` what the ``bench/`` scripts
run (see ``docs/architecture.md``).
"""
