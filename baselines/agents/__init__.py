"""Policies and what they produce: the clockwise scripted agent and the team heuristic
(chosen by name in :mod:`.heuristics`), the greedy policy of a Q-function, batched
episodes with their statistics, and demonstration files."""
