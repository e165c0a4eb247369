"""The top layer: the ``dgem`` command line and the backend registry.

Holds ``registry.py`` (:data:`registry.BACKENDS`, every backend the harness
compares, listed once), ``cli.py`` (the ``dgem`` command) and ``entry.py``
(its console script: signals answered in one line from the first moment,
with ``signals.py``).

May import: dgem, baselines, comparisons, harness.  Nothing imports it
except tests and the ``dgem`` entry point (docs/architecture.md).
"""
