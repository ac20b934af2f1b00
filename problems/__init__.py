"""Built-in problem files (the TOML files beside this module), loaded by hinfopt.load_problem."""
