"""``python -m tpmvs``: the same as the ``tpmvs`` command."""

import sys

from tpmvs.cli.main import main

sys.exit(main())
