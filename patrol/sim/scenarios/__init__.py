"""The paper's scenarios 0-5 (mission-model.md section 5) for the default mission, as package data."""
