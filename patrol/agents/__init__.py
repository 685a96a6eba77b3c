"""The three agents (environment, reactive, deliberative) and what they share: mission, timing, plans."""
