"""Suite-wide settings. Property tests run derandomized: the same examples on every machine and every run,
so a CI result is reproducible; ``pytest --hypothesis-profile=explore`` draws fresh examples instead."""

from hypothesis import settings

settings.register_profile("reproducible", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile("reproducible")
