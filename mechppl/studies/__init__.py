"""Studies: one engine (:mod:`.runner`) runs every study — a config (:mod:`.config`) in,
batches, one dataset (:mod:`.dataset`) out — and a reporter (:mod:`.reporters`) writes its
summary, tables and figures. ``mechppl study thesis-3.5|thesis-3.6`` (:mod:`.thesis`),
``thesis-5.4`` (:mod:`.chapter5`) and ``thesis-5.4-robot`` (:mod:`.robot`) are configs
with their reporters.
"""
