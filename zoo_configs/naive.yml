# Naive pooling (the paper's Appendix F): one reward model on the union of all teachers' labels, one SAC.
# Everything is LEMUR's (base_config); the algorithm fixes the population to one member.
base_config: lemur
