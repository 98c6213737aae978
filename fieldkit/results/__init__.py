"""Result folders (floor 1): the ``result.json`` every command writes beside its outputs (:mod:`.files`)."""
