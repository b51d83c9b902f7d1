"""The RecoGym-style recommender: 10,000 products, click-through rate (paper §4.2; spec recommender.md)."""
