"""Training: the arms' settings, the PPO variants, env stacks, callbacks and resume."""
