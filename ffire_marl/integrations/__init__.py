"""Integrations with outside training libraries: each submodule (``rllib``, ...) imports its
library at module level, so it is imported only when used and needs its own extra installed;
importing ``ffire_marl`` never imports this package."""
