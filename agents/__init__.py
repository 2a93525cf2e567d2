"""Training, comparison and verification tooling of safe-exo: the ``safe-exo`` console script
(:mod:`agents.cli`) and the modules behind its subcommands."""
