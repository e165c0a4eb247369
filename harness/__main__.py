"""``python -m harness``: the ``dgem`` command, as the console script runs it."""
from harness.entry import main

main()
