"""Compiler plumbing (floor 0/1): casadi expression graphs turned into fast callables.

- :mod:`.codegen` — a casadi ``SX`` function as straight-line Python source (math or numpy);
- :mod:`.codecache` — a casadi function compiled to C by gcc, cached on disk, called through ctypes.

Neither knows the vessel: the model (:mod:`fieldkit.model`), the controllers and the
identification hand them their functions.
"""
