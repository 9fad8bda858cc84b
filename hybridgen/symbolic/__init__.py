"""Symbolic layer (CasADi SX + Pinocchio): robot, dynamics, constraints, coordinates, operators, laws."""
