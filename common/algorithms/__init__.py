"""The algorithms, one folder each (after Acme's ``agents/jax/<name>/``): ``acting.py``
(the :class:`~scenaug.common.agent.Agent` actors run), ``learning.py`` (the
:class:`~scenaug.common.algorithms.interface.Algorithm` the learner trains, with
its networks and helpers beside it), and one registry line in
:data:`scenaug.common.config.method.BUILT_IN`. They live in common/ so that both
sides reach them without importing each other; pyproject.toml's import contract
keeps actors away from every learning half.
"""
