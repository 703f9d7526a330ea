"""The ``vpq`` command line: `main` parses the arguments and runs one command.

Before numpy is imported: its OpenBLAS on one thread, unless the environment says
otherwise. vpq_jax's matrix products are small (a face table times an eye), and after each
one OpenBLAS's threads spin waiting for the next: on a 2-core machine 1.6 % of a
`vpq best-view` of the 1.31 M-face icosphere's CPU time went to that spinning, beside the
threads that cast rays."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from ._main import main as main  # noqa: E402
