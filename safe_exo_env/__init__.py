"""safe_exo_env."""
