"""The query algorithms on a leaf table: likelihoods and probabilities, conditioning, mode, sampling, moments."""
