"""Policies and what they produce: the clockwise scripted agent, the greedy policy of a
Q-function, batched episodes with their statistics, and demonstration files."""
