"""The engines layer: LAMMPS and LIGGGHTS behind the native run folder.

``engine.ENGINES`` (the engine registry, with deck writers and runners in
``lammps/`` and ``liggghts/``), ``common`` (what both decks and readers
share) and ``backend`` (one ``run`` for every solver, native or engine,
and the ``Backend`` descriptor that the top layer's registry lists).

May import: dgem, baselines.
"""
