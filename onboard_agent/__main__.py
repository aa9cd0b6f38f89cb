"""``python -m onboard_agent`` is the ``batmobility`` command."""

from onboard_agent.cli import main

main()
