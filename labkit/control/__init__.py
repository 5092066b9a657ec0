"""Layer 2, control: IMC tuning (Eq. 7), the PI(D) controller shared with the firmware, closed-loop simulation, the real-time host loop, position control (controllers, IMC for the integrating plant, motion profiles) and the frequency response (sampled models, margins, describing functions).
What a controller does with a motor model; nothing here reads measurement files or talks to a board.
May import: the ground floor and labkit.motor."""
