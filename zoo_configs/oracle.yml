# The Oracle: LEMUR's pipeline on the teachers' ground-truth utilities (no queries), the paper's upper bound.
# It starts from zoo_configs/lemur.yml's block for each env and changes nothing, so it always shares LEMUR's settings.
base_config: lemur
