"""Imported by pytest before the test modules: udesmc first, so that its OpenBLAS setting applies
before numpy loads OpenBLAS (udesmc/__init__.py)."""

import udesmc  # noqa: F401
