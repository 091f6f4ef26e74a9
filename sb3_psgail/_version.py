"""The package version, read once from ``version.txt`` (the single source ``pyproject.toml`` also reads)."""

from pathlib import Path

__version__ = (Path(__file__).parent / "version.txt").read_text().strip()
