"""Everything that talks to gymnasium: twin envs, state injection, rollouts, evaluation, renders."""
