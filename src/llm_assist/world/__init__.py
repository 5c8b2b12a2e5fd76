"""World model: the semantic map, scenarios and the on-disk scenario format."""
