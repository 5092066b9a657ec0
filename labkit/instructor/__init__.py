"""Layer 6, instructor tools: exported results, grading, lesson checks for the grader, the survey, a simulated class.
What an instructor hands out, collects and grades.
May import: every layer below (motor, control, identification, hardware, lessons) and the ground floor."""
