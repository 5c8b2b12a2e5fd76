"""Closed-loop simulation: planner interface, simulator, controller, agents, history, observers."""
