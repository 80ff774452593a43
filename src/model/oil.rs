//! Oil properties from grade and temperature (MODEL.md §5). PLACEHOLDER — issue 2.
