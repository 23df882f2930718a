"""The file boundary: scenario files (TOML, strictly validated into a frozen ``Scenario``) and
the output files (time series, JSON metrics: atomic writes, no NaN).

It imports only the base modules, ``ehss.inputs``, ``ehss.model``, ``ehss.control`` and its own
modules; the simulator's result type only for annotations.  Its modules are private; the public
API is ``ehss``.
"""
