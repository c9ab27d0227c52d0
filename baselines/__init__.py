"""Baselines for ffire_marl: the clockwise scripted agent, demonstrations and the
four value-based learners of Hammond et al. (Q-network, SARSA, Dueling Q, Dueling-SARSA)."""
