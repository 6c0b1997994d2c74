"""Private implementation of :mod:`autolycus_mj.identification` (import from the package, not from here)."""
