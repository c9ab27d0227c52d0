"""The paper's experiment grid: its published numbers, settings and options, the grid
runner, statistics over seeds, the report, the figures and greedy evaluation."""
