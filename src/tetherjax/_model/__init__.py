"""The model: the Note's parameters and equations of motion."""
