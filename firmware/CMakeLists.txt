# Dependencies point one way: metrology <- sim <- hal <- controller.
# json/ (field helpers) serves dataset/ and sim/; dataset/ (file formats)
# sits beside sim: both build on metrology.
add_subdirectory(metrology)
add_subdirectory(json)
add_subdirectory(pipeline)
add_subdirectory(dataset)
add_subdirectory(sim)
add_subdirectory(hal)
add_subdirectory(controller)
add_subdirectory(tools)
add_subdirectory(controller)
