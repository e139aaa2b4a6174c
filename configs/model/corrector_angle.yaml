# The paper's net with the beam angle (rad) as a second input: the LDS-01 head spins, and its
# error may depend on where it points. Needs a beam_angle column that varies (real recordings).
hidden: 20
features: [reading, beam_angle]
