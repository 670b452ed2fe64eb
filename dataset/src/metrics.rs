//! Pose-error metrics: ADD, ADD-S, ADD(-S), the YCB-Video AUC, MSSD, MSPD (metres).
