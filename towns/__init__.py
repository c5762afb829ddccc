"""Town recipes: one TOML file per style."""
