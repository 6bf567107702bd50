# Dependencies point one way: metrology <- sim <- hal <- controller.
add_subdirectory(metrology)
add_subdirectory(sim)
add_subdirectory(dataset)
