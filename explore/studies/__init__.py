"""Research tools that are not the product: what the lookahead's demonstrations show."""
