"""The controllers: the registry and the compiled step contract (``_registry``), the prescribed
performance function, the extended state observers, the paper's controllers C1-C3, the open
loop and the baselines, each a frozen configuration and one compiled step.

It imports only the base modules, ``ehss.inputs``, ``ehss.model`` and its own modules; never
scenario files, the simulator or an application.  Its modules are private; the public API is
``ehss``.
"""
