"""What every layer of macgyver shares, below them all: the root of its errors.

The layers (``scorers`` -> ``sim`` -> ``drivers`` -> ``executive``) each import
downwards only; this package imports none of them, so any of them may import it.
"""
