"""Deformation method plugins: one module per method, each with ``conf/method/<name>.yaml``.

See :mod:`skelbench.method` for the protocol.
"""
