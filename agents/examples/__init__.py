"""Examples shipped with the package: importable from any folder once installed."""
