"""Entry point of `python -m dwd_codegen` (what `make generate` runs)."""

import sys

from dwd_codegen.cli import main

sys.exit(main())
