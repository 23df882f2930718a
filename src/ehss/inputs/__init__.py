"""Signals of time: the expression language of scenario files (parsing, exact derivatives), the
programs it compiles to for evaluation on a grid, and sampled signal files.

The lowest layer above the base modules (``ehss._jit``, ``ehss._params``, ``ehss._version``): it
imports only those and its own modules.  Its modules are private; the public API is ``ehss``.
"""
