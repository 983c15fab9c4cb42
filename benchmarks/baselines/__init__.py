"""Baseline algorithms of the paper's comparison that are not part of et_agent.

One module per algorithm (``cmore``, ``onpolicy`` with its ``trpl`` and ``ndp`` variants); the
harness methods in ``benchmarks.methods`` are thin shells around them.
"""
