# Shape of one parameter tensor (rows x cols, column-major data).
uint32 rows
uint32 cols
