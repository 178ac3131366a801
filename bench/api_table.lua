-- wrk: GET the rMSE table of a random run among the seeded 1..1000, so the load is not one
-- cached page.
math.randomseed(7)
request = function()
  return wrk.format("GET", "/api/v1/runs/" .. math.random(1, 1000) .. "/table")
end
