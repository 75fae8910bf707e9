"""Experience replay: uniform, prioritised (PER) and explanation-aware (XAER) buffers."""
