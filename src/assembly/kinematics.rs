//! Planar kinematics of the chain, generic over dual numbers (exact derivatives).
//! PLACEHOLDER — to be written (issue 2).
