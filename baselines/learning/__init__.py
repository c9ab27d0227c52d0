"""The four learners as one code path for R stacked runs: the learner config, the
networks, Adam, the replay and the trainer that steps environments and learns."""
