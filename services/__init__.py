"""actgen's services: thin processes that connect library code to the zenoh bus."""
