"""Monte Carlo and region-of-attraction studies: spec, sampling, batches, backends, statistics."""
