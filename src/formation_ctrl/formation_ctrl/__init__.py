"""Distributed formation control of unicycle robots (Sadowska et al.): the pure core and nodes."""
