"""Sub-commands of `twin`: one module each, discovered by twin.cli (see its docstring)."""
