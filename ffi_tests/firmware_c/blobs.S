/* The model blob and the scene dump, linked in by .incbin (paths from the build: TPCN_FW_MODEL and TPCN_FW_SCENES,
 * see run.sh). The model goes to .model (flash, counted as the model's size), the dump to .scenes (test data, counted
 * nowhere), as in the Rust firmware (ffi_tests/firmware/link/cortex-m.ld). */
    .section .model, "a"
    .balign 64
    .global tpcn_fw_model
    .global tpcn_fw_model_end
tpcn_fw_model:
    .incbin TPCN_FW_MODEL
tpcn_fw_model_end:

    .section .scenes, "a"
    .balign 8
    .global tpcn_fw_scenes
    .global tpcn_fw_scenes_end
tpcn_fw_scenes:
    .incbin TPCN_FW_SCENES
tpcn_fw_scenes_end:

    .section .note.GNU-stack, "", %progbits
