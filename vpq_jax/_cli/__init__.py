"""The ``vpq`` command line: `main` parses the arguments and runs one command."""

from ._main import main as main
