"""Training-data generation: simulate maps, randomise them, label them with ``quality``'s pure functions."""
