"""Reading and writing files: annotations, clouds, knowledge and perception files."""
