"""Applications built on the whole pipeline: the estimator benchmark and the paper's figures."""
