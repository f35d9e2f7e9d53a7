"""``python -m cpgjax``: the command line."""

from cpgjax.cli import main

main()
