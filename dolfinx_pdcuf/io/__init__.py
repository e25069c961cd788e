"""Output: XDMF files for ParaView (:mod:`.xdmf`) and matplotlib figures (:mod:`.plots`)."""
