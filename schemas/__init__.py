"""Arrow schemas of every artifact, the pipeline config models, and schema checks."""
