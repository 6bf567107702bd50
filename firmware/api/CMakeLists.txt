# pmdd's gRPC service (protocol/SPEC.md): the pmd.v1
# services on the controller, tokens and roles, the audit log. gRPC's
# server reflection comes from libgrpc++_reflection (Debian's
# libgrpc++-dev ships it without a pkg-config file of its own). tls.cpp
# makes and reads the TCP listener's certificate with libcrypto.
find_package(OpenSSL REQUIRED)
find_library(PMD_GRPCPP_REFLECTION grpc++_reflection REQUIRED)
add_library(pmd_api STATIC access.cpp convert.cpp request_ids.cpp server.cpp service_tool.cpp service_recipes.cpp service_measurements.cpp tls.cpp)
target_include_directories(pmd_api PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/firmware>)
target_link_libraries(pmd_api PUBLIC pmd_controller pmd_protocol PRIVATE pmd_version ${PMD_GRPCPP_REFLECTION} spdlog::spdlog OpenSSL::Crypto)
pmd_warnings(pmd_api)
