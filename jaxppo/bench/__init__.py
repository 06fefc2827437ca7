"""`jaxppo bench`: steps per second of jaxppo and its peers, as tables and plots."""
