"""Counterfactual replay and the paper's study: what other controllers would have done on the same water."""
