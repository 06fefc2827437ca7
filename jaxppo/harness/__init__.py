"""The benchmark and reference harness, beside the trainer: `jaxppo bench`'s rows (steps per
second of jaxppo and its peers, as tables and plots), the peer venvs and how a peer runs, and
the article reference `jaxppo check`'s full mode adds. Nothing of the trainer imports it."""
