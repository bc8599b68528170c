"""The "variant" participant kind: interchangeable participants, one chosen by one key."""
