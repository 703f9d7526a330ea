"""``python -m vpq_jax._cli``: the ``vpq`` command."""

import sys

from ._main import main

sys.exit(main())
