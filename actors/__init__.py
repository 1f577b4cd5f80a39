"""Deployable actors: each wires a pure module of ``moka_rt`` to keys, with no algorithm inside."""
