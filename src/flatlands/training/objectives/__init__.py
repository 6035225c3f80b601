"""Built-in training objectives, one module per method family; importing a module registers
its objectives (see :data:`flatlands.training.BUILTIN_OBJECTIVE_MODULES`)."""
