"""Layer 8, instructor tools: exported results, grading, lesson checks for the grader, the survey, a simulated class.
What an instructor hands out, collects and grades.
May import: every layer below (motor, control, measurement, fitting, discovery, hardware, lessons) and the ground floor."""
