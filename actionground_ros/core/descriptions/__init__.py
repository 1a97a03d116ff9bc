"""Built-in robot descriptions: the Agilex Piper (our own table) and the Franka Panda."""
