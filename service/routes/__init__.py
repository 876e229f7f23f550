"""HTTP routes, one module per resource; each is thin: validate, call storage or the job backend, shape the reply."""
