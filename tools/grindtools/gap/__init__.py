"""The model-gap workflow (./grind gap): docs/gap.md."""
