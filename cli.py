#!/usr/bin/env python3
"""`python cli.py ...` is the same as the `hybridgen ...` command."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from hybridgen.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
