"""The simulator: the sampled-data closed loop (one plain-Python source, compiled per controller
step and cached across processes), its fault checks, ``simulate`` and ``prepare``, batches of
variants and the real-time controller.

It imports only the layers below it (base, ``ehss.inputs``, ``ehss.model``, ``ehss.control``,
``ehss.files``) and its own modules; never an application or the CLI.  Its modules are private;
the public API is ``ehss``.
"""
