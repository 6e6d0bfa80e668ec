"""Studies: the closed loop (:mod:`.loop`) and the thesis's chapter-3 studies (:mod:`.thesis`).

``mechppl study thesis-3.5|thesis-3.6`` runs :func:`mechppl.studies.thesis.run_study`.
"""
