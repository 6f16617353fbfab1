"""One Prefect task per stage: load inputs, call howtransfer, validate, publish, return a reference."""
