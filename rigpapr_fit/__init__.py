"""rigpapr_fit: authoring. Turns a static PAPR cloud and a video into a rigged asset."""
