"""Shipped anchors of the CPG+GRU initialisation: two fixed-speed gaits and the genome made from them."""
