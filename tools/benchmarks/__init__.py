"""Benchmark programs behind ``bench``: one module per subcommand."""
