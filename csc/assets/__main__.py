"""`python -m csc.assets`: fetch every asset (what `make setup` runs); errors as one line."""

from __future__ import annotations

import sys

from csc.assets import AssetError, main

try:
    main()
except AssetError as err:
    print(f"csc: error: {err}", file=sys.stderr)
    sys.exit(1)
