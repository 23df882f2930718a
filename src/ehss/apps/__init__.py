"""The applications built on the simulator: ``ehss run``, the paper's reproduction, studies and
the inverse study, benchmarks and the leaderboard, campaigns, tuning, their reports and the
figures.

It imports every layer below it (base, ``ehss.inputs``, ``ehss.model``, ``ehss.control``,
``ehss.files``, ``ehss.sim``) and its own modules; never the CLI (``ehss._cli``) or the public
API (``ehss/__init__.py``), which sit on top.  Its modules are private; the public API is ``ehss``.
"""
