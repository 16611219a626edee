"""Studies: `[study]` plugins that run a paper's comparison as variants of a pipeline."""
