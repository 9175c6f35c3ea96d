"""Monte Carlo campaigns: the campaign file (:mod:`.spec`); runners, store, summaries and
regression checks build on it."""
