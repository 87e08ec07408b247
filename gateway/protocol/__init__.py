"""Protocol pieces both sides of the bus share (CiA 301 / CiA 402), where `canopen` does not give them."""
