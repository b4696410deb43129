# Utilitarian (the paper's Appendix F): LEMUR's m per-teacher reward models, one SAC on their arithmetic mean.
# Everything is LEMUR's (base_config); the algorithm itself fixes the population to one member at the simplex centre,
# without PSA or transfer.
base_config: lemur
