"""CPG + GRU gait generator (thesis §2.2–2.3, §3.2): Matsuoka oscillators, the PG-CPG, the PT-RNN
and the 2407-parameter genome. numpy and torch only; see docs/cpg.md for the design choices."""
