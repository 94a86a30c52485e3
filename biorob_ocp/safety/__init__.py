"""Safety of contact with people: the body regions' limits (ISO/TS 15066), the arm's reflected mass
and the energy a contact could receive along a motion."""
