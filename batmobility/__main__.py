"""``python -m batmobility`` is the ``batmobility`` command."""

from batmobility.cli import main

main()
