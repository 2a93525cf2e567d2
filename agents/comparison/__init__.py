"""The comparison: compare's runs, their summary, statistics, plots and oracles."""
