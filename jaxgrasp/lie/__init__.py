"""SO(3)/SE(3) toolkit (theory.md section 1): filled in by the lie modules."""
