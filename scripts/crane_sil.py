#!/usr/bin/env python3
"""Launcher script: ``python scripts/crane_sil.py run paper_5_1_step`` (same as ``crane-sil``)."""

import sys

from crane_ros.cli.main import main

if __name__ == '__main__':
    sys.exit(main())
