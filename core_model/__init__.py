"""Neural Assembler core: scene format, libraries, geometry, graphs, network, metrics. No viewer stack."""
