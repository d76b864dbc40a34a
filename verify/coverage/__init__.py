"""Coverage and object code: table, coefficient and path coverage, gcov statements and branches, MC/DC, object-code rules."""
