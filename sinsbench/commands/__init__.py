"""The ``sinsbench`` subcommands, one module each; :mod:`sinsbench.cli` builds the parser."""
