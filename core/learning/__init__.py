"""Learning: demonstrations, point-cloud datasets, motion predictors, training and evaluation."""
