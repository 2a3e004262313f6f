# Test support: the oracles of core/model (the plain reference propagation, the sparse-LU
# and recursion gamma^inf, the StepMsm-loop advance and settle) that only tests and
# benches link, out of core's public headers.
add_library(softservo_test_support model_oracles.cc)
add_library(softservo::test_support ALIAS softservo_test_support)
target_link_libraries(softservo_test_support PUBLIC softservo::model)
