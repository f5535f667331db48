"""``python -m hoikit.cli ...`` (what ``torchrun -m hoikit.cli train ...`` runs)."""

import sys

from .main import main

sys.exit(main())
