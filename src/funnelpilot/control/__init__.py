"""The control math: pure, with no sockets, clocks, files or printing. State in, command out.

Every controller honours one contract (``Controller`` in ``contract.py``): ``reset(t_s, state, reference)``,
``step(t_s, state, reference) -> Command`` and ``status() -> dict``. The offline simulator, the MAVLink client and
the log replay all drive the same objects.
"""
