"""`jaxppo check`: is a fast jaxppo result the result gymnasium would give?"""
