"""Tools around the loop: benchmarks, probes, the demo, the convergence study.

They may import everything; nothing in the core imports them, and they do not make a
run's numbers (``suite.version.code_version`` leaves them out).
"""
