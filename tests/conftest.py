"""Shared pytest set-up: the core modules are importable straight from src/ (no build needed)."""
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
for pkg in sorted((ROOT / 'src').iterdir()):
    if (pkg / 'package.xml').exists() and str(pkg) not in sys.path:
        sys.path.insert(0, str(pkg))
