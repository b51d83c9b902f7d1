"""A zenoh router from a json5 profile: the rendezvous of a multi-host run (deploy/zenoh/)."""
