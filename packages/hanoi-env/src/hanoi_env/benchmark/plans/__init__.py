"""Planning quality (Tables III and IV): grading text plans, reading them, PDDL plans, VLM query sets."""
