"""`jaxppo check`: is a fast jaxppo result the result gymnasium (and the article) would give?"""
