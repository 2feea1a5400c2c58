"""Committed output of ``make codegen`` (C solver, header, manifest); ``make build`` compiles it
into ``build/`` here, which is not committed."""

from pathlib import Path

GENERATED_DIR = Path(__file__).resolve().parent
