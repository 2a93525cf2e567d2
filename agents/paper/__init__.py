"""The paper's Section V: reproduce, its experiments and Fig. 5, synthesize."""
